"""The closed loop: environment (robot + scripted human), error regression, meta-prior
regulator and the MCAP log writer, composed step by step.

Each network step t, in this order:

1. observe the four joints and normalise them: X_t;
2. run one ER step with the meta-prior w_t active now;
3. compute E_r(t) (the window-mean reconstruction error);
4. sample w_{t+1} from the regulator;
5. take the prior's one-step prediction as the next target q*;
6. step the environment, in which the human acts as the task schedule says.

Row t of the log is written when X_{t+1} arrives. It holds what was seen and decided at t
and the consequence of that decision: the excess torque and human force of step 6, the
human's share of the gap between the target and its intent, and ``pred_error``, which
compares the prediction made at t with an observation the network had not seen.

``build_episode`` checks every input and builds the parts (nothing is written);
``run_loop`` runs them into a log writer; ``run_episode`` does both. ``run_lockstep`` runs B
episodes of one task and length side by side on one CPU, one batched ER call per step, each
writing the log it would write alone.
"""

from __future__ import annotations

import dataclasses
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from torobo_sim import __version__, paths
from torobo_sim.errors import UserError
from torobo_sim.fileio import check_output_path, sha256_file
from torobo_sim.logs.schema import INTERRUPTED_METADATA, LOG_SCHEMA
from torobo_sim.logs.writer import RunLogWriter
from torobo_sim.policies import policy_file, policy_identity, resolve_policy
from torobo_sim.robot.joints import normalise
from torobo_sim.robot.sensors import JointSensors
from torobo_sim.runner.step import infer, regulate, step_record

# Below this gap (normalised units, Euclidean over the 4 observed joints) between the target
# and the human's intent, the human's share of it is undefined (NaN).
SHARE_MIN_GAP = 0.05


def resolve_task(task: str | Path) -> Path:
    """A task name (``task1``) or a TOML path, to an existing task file."""
    p = Path(task)
    if p.suffix == ".toml":
        if not p.is_file():
            raise UserError(f"{p}: no such task file")
        return p
    candidate = paths.TASKS_DIR / f"{task}.toml"
    if not candidate.is_file():
        known = ", ".join(sorted(f.stem for f in paths.TASKS_DIR.glob("*.toml")))
        raise UserError(f"unknown task {str(task)!r}: expected one of {known} or a .toml file")
    return candidate


@dataclass
class EpisodeResult:
    path: Path
    steps: int
    interrupted: bool
    wall_s: float
    switches: int
    summary: dict = field(default_factory=dict)


# A --set key that is no task-file field: one factor on the E_r-valued regulation parameters
# (thr_low, thr_high, temp; ``regulator.scale_er_valued``), applied after the other overrides.
ER_SCALE_KEY = "regulation.er_scale"


def apply_overrides(protocol, overrides: dict | None):
    """Protocol with ``{"section.key": value}`` overrides applied (e.g. ``human.stiffness``,
    ``controller.gain_scale``, ``sensor.noise_std``), checked by the same validator as a task
    file (``env.protocol.check_sections``). ``regulation.er_scale = c`` multiplies the
    E_r-valued regulation parameters (after the other overrides) by c."""
    from torobo_sim.env.protocol import SECTIONS, check_sections

    if not overrides:
        return protocol
    overrides = dict(overrides)
    er_scale = overrides.pop(ER_SCALE_KEY, None)
    sections = {name: dict(getattr(protocol, name)) for name in SECTIONS}
    for key, value in overrides.items():
        section, _, name = str(key).partition(".")
        if not name or section not in SECTIONS:
            raise UserError(f"override {key!r}: expected SECTION.KEY with SECTION one of {', '.join(SECTIONS)}")
        if name not in SECTIONS[section]:
            extra = ", or er_scale" if section == "regulation" else ""
            raise UserError(f"override {key!r}: [{section}] has no field {name!r} "
                            f"(expected one of {', '.join(SECTIONS[section])}{extra})")
        sections[section][name] = value
    checked = check_sections("", sections)
    if er_scale is not None:
        from torobo_sim.pvrnn.regulator import scale_er_valued

        try:
            checked = check_sections("", {**checked, "regulation": scale_er_valued(checked["regulation"], er_scale)})
        except UserError as e:
            raise UserError(f"override: {e}") from None
    return dataclasses.replace(protocol, **checked)


def split_overrides(protocol, overrides: dict):
    """``overrides`` applied to ``protocol`` (``apply_overrides``) and the runner's own
    sections of the result: ``(protocol, controller options, sensor options)``, all validated."""
    out = apply_overrides(protocol, overrides)
    return out, dict(out.controller), dict(out.sensor)


def run_key(task_sha256: str, model_sha256: str, policy: str, seed: int, steps: int, overrides: dict | None,
            version: str = __version__) -> str:
    """A run's identity: the hex SHA-256 of the canonical JSON of the task file's content hash,
    the model's sha256, the policy (``policies.policy_identity``: a policy file by content), the seed, the steps, the overrides and the package
    version. Numbers in the overrides count by value (400 and 400.0 are one key)."""
    import hashlib
    import json

    def canon(v):
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v

    ident = {"task_sha256": task_sha256, "model_sha256": model_sha256, "policy": policy_identity(policy),
             "seed": int(seed),
             "steps": int(steps), "overrides": {k: canon(v) for k, v in (overrides or {}).items()},
             "version": version}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()


@dataclass
class Episode:
    """One checked, built episode: its protocol, parts and log metadata (nothing written)."""

    protocol: object
    total: int
    seeds: dict
    sim: object
    er: object
    regulator: object
    sensors: JointSensors
    metadata: dict
    out_path: Path | None
    force: bool


def episode_seeds(seed: int, protocol) -> dict:
    """Every random stream of a run, derived from its one seed (recorded in the log)."""
    return {"run": int(seed), "regulator": int(seed), "inference": int(seed) + 1,
            "human": int(protocol.human.get("seed", 0)) + int(seed), "sensor": int(seed) + 2}


def build_episode(task, model_path, policy: str = "adaptive", seed: int = 0, steps: int | None = None,
                  out_path=None, force: bool = False, overrides: dict | None = None,
                  past_schedule: bool = False) -> Episode:
    """Check every input (one-line UserErrors) and build the episode's parts. ``out_path``
    None: no log is planned (the Gymnasium environments), so no output path is checked.
    ``steps`` beyond the task's schedule are refused unless ``past_schedule`` (an interactive
    session, whose steps past the schedule are free)."""
    from torobo_sim.env.protocol import LESS_CONSTRAINED, load_protocol
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.pvrnn.inference import ErrorRegression
    from torobo_sim.pvrnn.regulator import MetaPriorRegulator, RegulationParams
    from torobo_sim.runner import environment

    if isinstance(seed, bool) or int(seed) < 0:
        raise UserError(f"seed {seed}: must be a non-negative integer")
    spec = resolve_policy(policy)
    task_file = resolve_task(task)
    overrides = dict(overrides or {})
    protocol, controller, sensor = split_overrides(load_protocol(task_file), overrides)
    if spec.regulation:  # a policy file's values replace the task's
        regulation = {**protocol.regulation, **spec.regulation}
        try:
            RegulationParams(**regulation)
        except UserError as e:
            raise UserError(f"{policy_file(policy)}: {e}") from None
        protocol = dataclasses.replace(protocol, regulation=regulation)
    model_path = Path(model_path)
    model, meta = load_model(model_path)
    if meta.get("data") != protocol.data:
        raise UserError(f"{model_path}: checkpoint was trained on {meta.get('data')!r} data, "
                        f"but {protocol.name} needs a model trained on {protocol.data!r}")
    total = protocol.total_steps if steps is None else int(steps)
    if total <= 0:
        raise UserError(f"steps {steps}: must be positive")
    if total > protocol.total_steps and not past_schedule:
        raise UserError(f"steps {steps}: {task_file.name} has {protocol.total_steps} steps; "
                        "expected at most that many")
    out_path = None if out_path is None else check_output_path(out_path, force)
    seeds = episode_seeds(seed, protocol)
    sensors = JointSensors(seeds["sensor"], **sensor)
    if LESS_CONSTRAINED in protocol.primitives and seeds["human"] in recording_seeds():
        raise UserError(f"seed {seed}: the human's seed {seeds['human']} is that of a kinesthetic training "
                        "recording; a Task 3 run must not replay its training data, choose another seed")
    sim = environment.make(protocol, seeds["human"], controller=controller)
    window = int(protocol.inference["window"])
    er = ErrorRegression(model, window=window, iterations=int(protocol.inference["iterations"]),
                         lr=float(protocol.inference["lr"]), seed=seeds["inference"],
                         precision=protocol.inference["precision"])
    regulator = MetaPriorRegulator(RegulationParams(**protocol.regulation), policy=spec.rule,
                                   seed=seeds["regulator"], window=window)
    # Files are named by content hash and base name, never by an absolute path, so that logs
    # made in two checkouts compare equal.
    model_sha256 = sha256_file(model_path)
    metadata = {
        "run_key": run_key(protocol.sha256, model_sha256, policy, seed, total, overrides),
        "task": protocol.name, "task_file": task_file.read_text(), "task_file_name": task_file.name,
        "task_sha256": protocol.sha256,
        "model": model_path.stem, "model_sha256": model_sha256,
        "model_data": meta.get("data"), "policy": spec.name, "seed": int(seed), "seeds": seeds,
        "steps": total, "regulation": protocol.regulation, "inference": protocol.inference,
        "human": protocol.human, "controller": controller, "sensor": sensor, "structured": protocol.structured,
        "overrides": overrides, "version": __version__, "log_schema": LOG_SCHEMA,
        "network_hz": sim.network_hz, "physics_hz": sim.physics_hz,
        "observed_joints": list(sim.observed_joints),
    }
    if spec.file_sha256:
        metadata.update(policy_file=spec.file_text, policy_sha256=spec.file_sha256)
    return Episode(protocol=protocol, total=total, seeds=seeds, sim=sim, er=er, regulator=regulator,
                   sensors=sensors, metadata=metadata, out_path=out_path, force=force)


class EpisodeLoop:
    """One episode between network steps: ``observe(t)`` reads X_t and completes row t - 1,
    ``act(t, inf)`` records row t and steps the environment on its target. ``run_loop`` drives
    one, ``run_lockstep_loop`` several in lockstep."""

    def __init__(self, ep: Episode, writer: RunLogWriter, progress=None, log_transforms: bool = True,
                 observers=None):
        self.ep, self.writer, self.progress = ep, writer, progress
        self.log_transforms, self.observers = log_transforms, observers
        self.pending = self.state = None
        self.done = self.switches = 0
        self.q_seen = self.x_t = None
        self.obs = ep.sim.reset()

    def observe(self, t: int) -> np.ndarray:
        """X_t; row t - 1 is complete (its step has run) and is written."""
        self.q_seen = self.ep.sensors.read(self.obs.q, t)
        x_t = normalise(self.q_seen)
        if self.pending is not None:
            self.pending.update(consequence(self.pending, self.obs, x_t))
            self.writer.write_step(self.pending)
            if self.observers is not None:  # live hook: row t - 1 and its latent states, poses, joints
                self.observers.step(self.pending, self.state)
            self.done += 1
            if self.progress:
                self.progress(self.done, self.ep.total)
        self.x_t = x_t
        return x_t

    def act(self, t: int, inf) -> None:
        """Row t's fields known at t, its latent states and poses; the env step on its target."""
        from torobo_sim.live.sink import capture  # live hook

        sim = self.ep.sim
        self.switches += int(inf.switched)
        phase, primitive = sim.schedule(t)
        self.pending = step_record(t, self.obs, phase, primitive, self.q_seen, self.x_t, inf, self.ep.er.iterations,
                                   sim.intention(t))
        res = inf.res
        self.writer.write_states(t, self.obs.time, inf.w, res.d_l1, res.d_l2)
        if self.log_transforms:
            self.writer.write_transforms(t, self.obs.time, *sim.link_poses())
        self.state = capture(res, sim) if self.observers is not None else None  # live hook
        self.obs = sim.step(inf.q_target)


def run_loop(ep: Episode, writer: RunLogWriter, stop, progress=None, log_transforms: bool = True,
             observers=None) -> tuple[int, int]:
    """Run ``ep`` to its end (or until ``stop.stopped``), one log row per network step;
    returns (rows written, regime switches). ``observers``: ``live.sink.StepObservers``, given
    each row when it is complete."""
    loop = EpisodeLoop(ep, writer, progress=progress, log_transforms=log_transforms, observers=observers)
    for t in range(ep.total + 1):
        x_t = loop.observe(t)
        if t == ep.total or stop.stopped:
            break
        loop.act(t, infer(ep.er, ep.regulator, x_t))
    return loop.done, loop.switches


def run_lockstep_loop(eps: list, logs: list, stop, log_transforms: bool = True) -> list:
    """Run B episodes of one length in lockstep, one batched ER call per network step
    (``BatchedErrorRegression``); each episode's log is exactly the one ``run_loop`` writes
    for it alone. ``logs``: (writer, observers) per episode. Returns [(rows written, regime
    switches)] per episode."""
    from torobo_sim.pvrnn.inference import BatchedErrorRegression

    total = eps[0].total
    if any(ep.total != total for ep in eps):
        raise UserError(f"lockstep episodes need one length, got {sorted({ep.total for ep in eps})} steps")
    loops = [EpisodeLoop(ep, w, log_transforms=log_transforms, observers=o) for ep, (w, o) in zip(eps, logs)]
    ber = BatchedErrorRegression([ep.er for ep in eps])
    for t in range(total + 1):
        xs = [loop.observe(t) for loop in loops]
        if t == total or stop.stopped:
            break
        results = ber.step(xs, [ep.regulator.w for ep in eps])
        for loop, ep, res in zip(loops, eps, results):
            loop.act(t, regulate(ep.regulator, res))
    return [(loop.done, loop.switches) for loop in loops]


def consequence(row: dict, obs_next, x_next: np.ndarray) -> dict:
    """The fields of row t that the env step executing its target produced: excess torque,
    human force, the human's share of the gap, and the prospective prediction error."""
    return {
        "excess_torque": obs_next.excess_torque, "human_force": float(np.sum(obs_next.human_force)),
        "human_force_vec": obs_next.human_force_vec,
        "human_share": human_share(row["x_pred"], row["x_human"], normalise(obs_next.q)),
        "pred_error": prospective_prediction_error(row["x_pred"], x_next),
    }


def _open_log(ep: Episode, live=None):
    """The episode's log writer, with the scene's geometry, and its observers (the log's
    Foxglove scene and the live sinks ``live``); nothing is left half-written on a failure."""
    from torobo_sim.live.sink import StepObservers  # live hook

    writer = RunLogWriter(ep.out_path, ep.metadata, force=ep.force)
    try:
        writer.add_metadata("geometry", {"geoms": ep.sim.geometry()})
        return writer, StepObservers(writer, ep.metadata, ep.sim.geometry(), live)  # live hook: log scene + live sinks
    except BaseException:
        writer.discard()
        raise


def _mark_interrupted(writer: RunLogWriter, stop, done: int) -> None:
    writer.add_metadata(INTERRUPTED_METADATA, {"signal": stop.signal_name or "", "completed_steps": str(done)})


def run_episode(task, model_path, policy: str = "adaptive", seed: int = 0, steps: int | None = None,
                out_path=None, force: bool = False, overrides: dict | None = None,
                progress=None, log_transforms: bool = True, live=None, stop=None) -> EpisodeResult:
    """Run one model through one task and log it to ``out_path`` (MCAP).

    Everything that can be checked is checked before the log is created; a simulator
    failure discards the partial log; SIGINT/SIGTERM end the run after the current step
    with a finished, valid log. ``progress`` is an optional callable(step, total).
    ``live``: optional live sinks (``torobo_sim.live``), given each row as it completes.
    ``stop``: optional object whose ``.stopped`` (with ``.signal_name``) ends the run as a
    signal would (a sweep's stop, set by its driver).
    """
    from torobo_sim.runner.interrupt import StopFlag

    if out_path is None:
        raise UserError("run_episode: out_path (the MCAP log to write) is required")
    ep = build_episode(task, model_path, policy=policy, seed=seed, steps=steps, out_path=out_path,
                       force=force, overrides=overrides)
    t0 = time.perf_counter()
    writer, observers = _open_log(ep, live)
    try:
        with StopFlag() as flag:
            either = _EitherStop(flag, stop)
            done, switches = run_loop(ep, writer, either, progress=progress, log_transforms=log_transforms,
                                      observers=observers)
            interrupted = either.stopped
            if interrupted:
                _mark_interrupted(writer, either, done)
        writer.close()
    except BaseException:
        writer.discard()
        raise
    finally:
        observers.close()  # live hook
    return EpisodeResult(path=ep.out_path, steps=done, interrupted=interrupted,
                         wall_s=time.perf_counter() - t0, switches=switches)


def run_lockstep(task, model_paths: list, seeds: list, out_paths: list, policy="adaptive", steps: int | None = None,
                 force: bool = False, overrides: dict | None = None, log_transforms: bool = True) -> list:
    """Run B episodes of one task and length in lockstep on one CPU: B simulations, one batched
    ER call per network step. Episode b (``model_paths[b]``, ``seeds[b]``, ``policy`` or
    ``policy[b]``) writes ``out_paths[b]``, the same log ``run_episode`` writes for it alone.
    Every input is checked and every episode built before any log is created; a failure
    discards all the partial logs; SIGINT/SIGTERM end all after the current step."""
    from torobo_sim.runner.interrupt import StopFlag

    n = len(model_paths)
    policies = [policy] * n if isinstance(policy, str) else list(policy)
    if n == 0 or len(seeds) != n or len(out_paths) != n or len(policies) != n:
        raise UserError(f"lockstep: {n} models, {len(seeds)} seeds, {len(out_paths)} outputs, "
                        f"{len(policies)} policies: expected one of each per episode")
    if len({Path(p).resolve() for p in out_paths}) != n:
        raise UserError("lockstep: two episodes write the same output file")
    eps = [build_episode(task, m, policy=p, seed=s, steps=steps, out_path=o, force=force, overrides=overrides)
           for m, s, o, p in zip(model_paths, seeds, out_paths, policies)]
    if len({ep.total for ep in eps}) > 1:
        raise UserError(f"lockstep episodes need one length, got {sorted({ep.total for ep in eps})} steps")
    t0 = time.perf_counter()
    logs = []
    try:
        for ep in eps:
            logs.append(_open_log(ep))
        with StopFlag() as stop:
            counts = run_lockstep_loop(eps, logs, stop, log_transforms=log_transforms)
            interrupted = stop.stopped
            if interrupted:
                for (writer, _), (done, _) in zip(logs, counts):
                    _mark_interrupted(writer, stop, done)
        for writer, _ in logs:
            writer.close()
    except BaseException:
        for writer, _ in logs:
            writer.discard()
        raise
    finally:
        for _, observers in logs:
            observers.close()
    wall = time.perf_counter() - t0
    return [EpisodeResult(path=ep.out_path, steps=done, interrupted=interrupted, wall_s=wall, switches=sw)
            for ep, (done, sw) in zip(eps, counts)]


class _EitherStop:
    """Stopped when the run's own signal flag or the caller's ``stop`` is."""

    def __init__(self, flag, other=None):
        self._flags = [f for f in (flag, other) if f is not None]

    @property
    def stopped(self) -> bool:
        return any(f.stopped for f in self._flags)

    @property
    def signal_name(self):
        return next((f.signal_name for f in self._flags if f.stopped), None)


def recording_seeds() -> set[int]:
    """Human seeds of the shipped kinesthetic recordings (``models/data/kinesthetic_seed<S>.npz``)."""
    found = (re.fullmatch(r"kinesthetic_seed(-?\d+)", p.stem) for p in (paths.MODELS_DIR / "data").glob("*.npz"))
    return {int(m.group(1)) for m in found if m}


def prospective_prediction_error(x_pred: np.ndarray, x_next: np.ndarray) -> float:
    """Prospective prediction error: mean_i |x_pred_i - X_{t+1, i}|,
    the prediction made at t against the observation that arrives at t + 1."""
    return float(np.mean(np.abs(np.asarray(x_pred) - np.asarray(x_next))))


def human_share(x_target: np.ndarray, x_intent: np.ndarray, x_reached: np.ndarray) -> float:
    """The share of the gap between the robot's target and the human's intent that the human
    imposed in one step (normalised units, the 4 observed joints):

        s = <x_reached - x_target, x_intent - x_target> / ||x_intent - x_target||^2

    1 when the arm ends where the human meant it to, 0 when it ends on the robot's target;
    NaN without contact or when ||x_intent - x_target|| < SHARE_MIN_GAP."""
    gap = np.asarray(x_intent, float) - np.asarray(x_target, float)
    g2 = float(gap @ gap)
    if not np.isfinite(g2) or g2 < SHARE_MIN_GAP ** 2:
        return float("nan")
    return float((np.asarray(x_reached, float) - np.asarray(x_target, float)) @ gap / g2)

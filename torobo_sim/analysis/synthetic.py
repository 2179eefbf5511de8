"""Synthetic run logs in the real format (RunLogWriter), for tests and the analysis bench.

Two levels: ``write_log`` writes given columns exactly (for hand-computed expectations), and
``simulate`` makes a plausible run (task schedule, regime switches, regime-dependent metrics,
latent states that cluster by regime, a moving robot) from one seed.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torobo_sim.datasets import KINESTHETIC, PFSM
from torobo_sim.logs.metadata import run_record
from torobo_sim.logs.schema import LOG_SCHEMA
from torobo_sim.logs.writer import RunLogWriter

# The study's published regulation sets (docs/method.md): w_L 0.01 for the structured tasks,
# 0.001 for the less constrained one; a synthetic task takes the set of its kind.
STUDY_REGULATION = {
    True: {"w_high": 1.0, "w_low": 0.01, "thr_low": 0.0005, "thr_high": 0.040, "temp": 0.005, "w_initial": "high"},
    False: {"w_high": 1.0, "w_low": 0.001, "thr_low": 0.005, "thr_high": 0.040, "temp": 0.001, "w_initial": "high"},
}


@dataclass(frozen=True)
class SyntheticTask:
    """What a synthetic log says of its task: its ``name`` (a label), whether it is
    ``structured`` (blocks of [100 free, 200 interaction] steps; else every step is
    interaction) and its ``regulation`` (default the study's set for its kind)."""

    name: str
    structured: bool = True
    regulation: dict | None = None

    @property
    def model_data(self) -> str:
        """The data its models are trained on: PFSM data for a structured task, the
        kinesthetic recordings for the less constrained one (as the study's)."""
        return PFSM if self.structured else KINESTHETIC

    @property
    def values(self) -> dict:
        return dict(STUDY_REGULATION[self.structured] if self.regulation is None else self.regulation)


def as_task(task) -> SyntheticTask:
    """A ``SyntheticTask`` of a label (structured), a ``SyntheticTask`` or a loaded task file
    (anything with ``name``, ``structured`` and a ``regulation`` with ``as_dict``)."""
    if isinstance(task, SyntheticTask):
        return task
    if isinstance(task, str):
        return SyntheticTask(task)
    return SyntheticTask(task.name, task.structured, task.regulation.as_dict())


def default_tasks() -> tuple[SyntheticTask, ...]:
    """Two structured tasks and a less constrained one, as in the study."""
    return (SyntheticTask("structured_a"), SyntheticTask("structured_b"), SyntheticTask("unstructured", False))


STEP_HZ = 10.0
POLICY_CODES = {"adaptive": 0, "fixed-high": 1, "fixed-low": 2}
SCALARS = ("recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque",
           "human_force", "free_energy")
VECTORS4 = ("q_obs", "q_target", "x_obs", "x_pred", "x_recon")
VECTORS6 = ("human_force_vec", "hand_pos")

# A small robot: body name (as in /tf) -> geoms (MuJoCo conventions: size triple, local pos, quat wxyz).
GEOMETRY = [
    {"body": "base_link", "type": "box", "size": [0.15, 0.12, 0.05], "pos": [0, 0, 0.05], "quat": [1, 0, 0, 0], "rgba": [0.5, 0.5, 0.5, 1]},
    {"body": "torso/link_2", "type": "cylinder", "size": [0.1, 0.25, 0], "pos": [0, 0, 0.25], "quat": [1, 0, 0, 0], "rgba": [0.7, 0.7, 0.7, 1]},
    {"body": "head/link_2", "type": "sphere", "size": [0.09, 0, 0], "pos": [0, 0, 0], "quat": [1, 0, 0, 0], "rgba": [0.9, 0.9, 0.9, 1]},
    {"body": "left_arm/link_1", "type": "capsule", "size": [0.04, 0.12, 0], "pos": [0, 0, -0.12], "quat": [1, 0, 0, 0], "rgba": [0.2, 0.4, 0.8, 1]},
    {"body": "left_arm/link_4", "type": "capsule", "size": [0.035, 0.1, 0], "pos": [0, 0, -0.1], "quat": [1, 0, 0, 0], "rgba": [0.2, 0.4, 0.8, 1]},
    {"body": "right_arm/link_1", "type": "capsule", "size": [0.04, 0.12, 0], "pos": [0, 0, -0.12], "quat": [1, 0, 0, 0], "rgba": [0.8, 0.3, 0.2, 1]},
    {"body": "right_arm/link_4", "type": "capsule", "size": [0.035, 0.1, 0], "pos": [0, 0, -0.1], "quat": [1, 0, 0, 0], "rgba": [0.8, 0.3, 0.2, 1]},
    {"body": "right_arm/link_4", "type": "box", "size": [0.03, 0.03, 0.02], "pos": [0, 0, -0.22], "quat": [0.7071068, 0.7071068, 0, 0], "rgba": [0.3, 0.3, 0.3, 1]},
]


def schedule(task, steps: int) -> np.ndarray:
    """Phase of each step: a structured task repeats [100 free, 200 interaction]; else all interaction."""
    t = np.arange(steps)
    if as_task(task).structured:
        return np.where(t % 300 < 100, "free", "interaction")
    return np.full(steps, "interaction")


def run_metadata(task, model: str, policy: str, seed: int, regulation: dict | None = None) -> dict:
    """The ``run`` record of a synthetic log (``logs.metadata.run_record``)."""
    task = as_task(task)
    reg = task.values if regulation is None else dict(regulation)
    return run_record(
        run_key="synthetic", mode="run", task=task.name, task_file=f"# synthetic {task.name}\n",
        task_file_name=f"{task.name}.toml", task_sha256="0" * 64, structured=task.structured, model=model,
        model_sha256="0" * 64, model_data=task.model_data, policy=policy, seed=seed, seeds={"run": seed}, steps=0,
        regulation=reg, inference={}, human={}, controller={}, sensor={}, overrides={}, version="synthetic",
        log_schema=LOG_SCHEMA, network_hz=STEP_HZ, physics_hz=500.0, observed_joints=[])


def write_log(path, task, model: str, policy: str, columns: dict, *, seed: int = 0,
              regulation: dict | None = None, states: dict | None = None, transforms: dict | None = None,
              geometry: list | None = None, force: bool = False, drop_fields=(),
              provenance: dict | None = None) -> Path:
    """Write a log of ``task`` (a label, a ``SyntheticTask`` or a task file, ``as_task``) whose step columns are exactly ``columns`` (``w`` and ``phase`` needed;
    missing metrics default to 0, vectors to zeros). ``states``: d_l1 (T, 60), d_l2 (T, 30).
    ``transforms``: names, pos (T, n, 3), quat (T, n, 4). ``drop_fields``: fields left unset.
    ``provenance``: the log's ``provenance`` record (default: made now, ``logs.provenance``)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    n = len(columns["w"])
    cols = {"step": np.arange(n), "time": np.arange(n) / STEP_HZ, "primitive": np.full(n, "")}
    cols.update({k: np.zeros(n) for k in SCALARS})
    cols.update({k: np.zeros((n, 4)) for k in VECTORS4})
    cols.update({k: np.zeros((n, 6)) for k in VECTORS6})
    cols["er_iterations"] = np.zeros(n, dtype=int)
    cols.update(columns)
    writer = RunLogWriter(path, run_metadata(task, model, policy, seed, regulation), force=force,
                          provenance=provenance)
    try:
        if geometry is not None:
            writer.add_metadata("geometry", {"geoms": geometry})
        for t in range(n):
            rec = {}
            for k, v in cols.items():
                if k in drop_fields:
                    continue
                x = v[t]
                rec[k] = x.tolist() if isinstance(x, np.ndarray) else (x.item() if hasattr(x, "item") else x)
            writer.write_step(rec)
            if states is not None:
                writer.write_states(t, float(cols["time"][t]), float(cols["w"][t]), states["d_l1"][t], states["d_l2"][t])
            if transforms is not None:
                writer.write_transforms(t, float(cols["time"][t]), transforms["names"], transforms["pos"][t], transforms["quat"][t])
    except BaseException:
        writer.discard()
        raise
    return writer.close()


def regime_sequence(task, policy: str, phase: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """True = high-w. Adaptive: high in free phases; in interaction, alternating high/low
    segments of 15-60 steps. Fixed policies: constant."""
    n = len(phase)
    if policy == "fixed-high":
        return np.ones(n, dtype=bool)
    if policy == "fixed-low":
        return np.zeros(n, dtype=bool)
    high = np.ones(n, dtype=bool)
    t, state = 0, True
    while t < n:
        length = int(rng.integers(15, 61))
        high[t:t + length] = state
        state = not state
        t += length
    high[phase == "free"] = True
    return high


def simulate(task, policy: str, seed: int, steps: int = 3000, model_index: int = 0,
             effect: float = 1.0, robot: bool = False) -> dict:
    """A plausible synthetic run: {'columns', 'states', 'transforms', 'geometry'}.

    Low w gives (times ``effect``) lower reconstruction and prediction error, higher KL
    and, in interaction, lower excess torque; each model has its own offset."""
    task = as_task(task)
    rng = np.random.default_rng([seed, model_index, _task_code(task.name), POLICY_CODES[policy]])
    reg = task.values
    phase = schedule(task, steps)
    high = regime_sequence(task, policy, phase, rng)
    w = np.where(high, reg["w_high"], reg["w_low"])
    inter = phase == "interaction"
    t = np.arange(steps)
    off = 0.1 * model_index
    noise = lambda scale: scale * rng.standard_normal(steps)  # noqa: E731
    recon = np.abs(0.02 + (0.02 * effect * high + 0.01 * inter) * (1 + off) + noise(0.004))
    csum = np.concatenate([[0.0], np.cumsum(recon)])
    start = np.maximum(t + 1 - 100, 0)
    recon_avg = (csum[t + 1] - csum[start]) / (t + 1 - start)  # E_r over the last <= 100 steps
    kl1 = np.abs(0.5 + 1.5 * effect * ~high * (1 + off) + noise(0.1))
    kl2 = np.abs(0.2 + 0.4 * effect * ~high * (1 + off) + noise(0.05))
    x_obs = 0.7 * np.stack([np.sin(2 * np.pi * t / 20 + k) for k in range(4)], axis=1)
    x_next = np.vstack([x_obs[1:], x_obs[-1:]])
    x_pred = x_next + (0.05 + 0.05 * effect * high[:, None]) * rng.standard_normal((steps, 4))
    pred = np.mean(np.abs(x_pred - x_next), axis=1)
    pred[-1] = np.nan
    torque = np.abs(np.where(inter, 1.5 + 1.5 * effect * high * (1 + off), 0.2) + noise(0.2))
    hand = np.tile([0.3, 0.2, 1.0, 0.3, -0.2, 1.0], (steps, 1)) + 0.05 * np.sin(t / 5.0)[:, None]
    force = np.where(inter[:, None], 5.0, 0.0) * np.stack([np.sin(t / 7.0 + k) for k in range(6)], axis=1)
    cols = {"phase": phase, "primitive": np.where(inter, "A", ""), "w": w, "x_obs": x_obs, "x_pred": x_pred,
            "x_recon": x_obs + 0.01, "q_obs": x_obs, "q_target": x_pred, "recon_error": recon,
            "recon_error_avg": recon_avg, "kl_l1": kl1, "kl_l2": kl2, "pred_error": pred,
            "excess_torque": torque, "human_force": np.linalg.norm(force[:, :3], axis=1) + np.linalg.norm(force[:, 3:], axis=1),
            "human_force_vec": force, "hand_pos": hand, "free_energy": recon * 100 + kl1}
    centre1 = np.where(high[:, None], 0.6, -0.6) * np.ones((steps, 60))
    centre2 = np.where(high[:, None], -0.4, 0.4) * np.ones((steps, 30))
    phase_sig = np.sin(2 * np.pi * t / 20)[:, None]
    states = {"d_l1": np.tanh(centre1 + 0.3 * phase_sig + 0.1 * rng.standard_normal((steps, 60))),
              "d_l2": np.tanh(centre2 + 0.1 * rng.standard_normal((steps, 30)))}
    out = {"columns": cols, "states": states, "transforms": None, "geometry": None}
    if robot:
        out["transforms"], out["geometry"] = robot_transforms(steps), GEOMETRY
    return out


def robot_transforms(steps: int) -> dict:
    """World poses of GEOMETRY's bodies: a fixed trunk and arms swinging about y."""
    names = list(dict.fromkeys(g["body"] for g in GEOMETRY))
    base = {"base_link": [0, 0, 0.6], "torso/link_2": [0, 0, 0.7], "head/link_2": [0, 0, 1.3],
            "left_arm/link_1": [0, 0.25, 1.15], "left_arm/link_4": [0.05, 0.25, 0.9],
            "right_arm/link_1": [0, -0.25, 1.15], "right_arm/link_4": [0.05, -0.25, 0.9]}
    t = np.arange(steps)
    angle = 0.5 * np.sin(2 * np.pi * t / 20)
    pos = np.zeros((steps, len(names), 3))
    quat = np.zeros((steps, len(names), 4))
    for i, n in enumerate(names):
        pos[:, i] = base[n]
        moving = "arm" in n
        a = angle if moving else np.zeros(steps)
        quat[:, i] = np.stack([np.cos(a / 2), np.zeros(steps), np.sin(a / 2), np.zeros(steps)], axis=1)
    return {"names": names, "pos": pos, "quat": quat}


def _task_code(name: str) -> int:
    """A task's number in the generator's seed: its name's last digit, or a checksum of it."""
    return int(name[-1]) if name[-1:].isdigit() else zlib.crc32(name.encode()) % 1000 + 10


def write_simulated(path, task, model: str, policy: str, seed: int = 0, steps: int = 3000,
                    model_index: int = 0, effect: float = 1.0, robot: bool = False, force: bool = False,
                    provenance: dict | None = None) -> Path:
    sim = simulate(task, policy, seed, steps, model_index, effect, robot)
    return write_log(path, task, model, policy, sim["columns"], seed=seed, states=sim["states"],
                     transforms=sim["transforms"], geometry=sim["geometry"], force=force, provenance=provenance)


def write_experiment(folder, models: int = 4, tasks=None,
                     policies=("adaptive", "fixed-high", "fixed-low"), steps: int = 3000, seed: int = 0,
                     effect: float = 1.0, robot: bool = False) -> list[Path]:
    """A full synthetic experiment set: one log per model x task x policy in ``folder``
    (``tasks``: labels, ``SyntheticTask`` s or task files; default ``default_tasks()``)."""
    tasks = [as_task(t) for t in (default_tasks() if tasks is None else tasks)]
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for mi in range(models):
        for task in tasks:
            for policy in policies:
                model = f"pfsm_seed{mi}" if task.structured else f"kin_seed{mi}"
                out.append(write_simulated(folder / f"{task.name}_{model}_{policy}.mcap", task, model, policy,
                                           seed=seed, steps=steps, model_index=mi, effect=effect, robot=robot))
    return out

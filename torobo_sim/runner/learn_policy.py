"""Learn a regulation policy by CMA-ES (``torobo-sim learn-policy``; docs/learned_policy.md).

The search variables ``theta`` are the study's rule relative to the task's calibrated values
(``theta_to_regulation``); a candidate's score is the mean objective J = C + lambda * L_A
(``torobo_sim.analysis.objectives``) over its training episodes: every model on every
training seed, each episode the one step of ``runner.episode`` driven by the adaptive rule
with the candidate's values (its rows are those the Gymnasium meta-prior environment gives
under ``RegulatorRule``), the episodes of one generation in parallel as Ray tasks. The optimiser's state is checkpointed after
every generation, so the same call resumes.

The checkpoint (``OUT.json.ckpt``) is numbers and text only, never a pickle: an ``.npz`` read
with ``allow_pickle=False`` holding the search's JSON (settings, lambda, every evaluated
candidate) and CMA-ES's numerical state after the last generation (mean, step size,
covariance, counters). Resuming re-creates the strategy from its seed and replays the
recorded generations (``ask`` draws the same candidates from the same seed, ``tell`` gets the
recorded scores), then checks the result against the stored numbers, so the resumed search
continues exactly as the uninterrupted one would have.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from torobo_sim import __version__
from torobo_sim.errors import UserError
from torobo_sim.fileio import atomic_write, check_output_path, write_json
from torobo_sim.policies import LEARNED_FIELDS, POLICY_FILE_FORMAT

# theta = (ln(Thr_H/Thr_H0), ln(Thr_L/Thr_L0), ln(Temp/Temp0), g): the bounds of the search.
THETA_NAMES = ("ln_thr_high_ratio", "ln_thr_low_ratio", "ln_temp_ratio", "slope_gain")
X0 = (0.0, 0.0, 0.0, 0.0)  # the starting point: the task's calibrated study rule
BOUNDS = ([-4.0, -4.0, -4.0, -20.0], [4.0, 4.0, 4.0, 20.0])
SIGMA0 = 1.0        # CMA-ES's initial step size, in theta's units
PENALTY = 1.0e6     # the score of an infeasible theta (Thr_L >= Thr_H)
OPTIMIZER = "CMA-ES (cma {version}), sigma0 {sigma0}, bounds {bounds}, popsize {popsize}"
TRAIN_SEEDS = (200,)
TRAIN_STEPS = 900
POPSIZE = 6         # CMA-ES's population per generation
LAMBDA_SCALES = (0.25, 1.0, 4.0)
CHECKPOINT_FORMAT = "torobo_sim.learn_policy.checkpoint/2"
# CMA-ES's numerical state kept in the checkpoint (compared after the replay on resume).
ES_NUMBERS = ("es_mean", "es_sigma", "es_C", "es_pc", "es_ps", "es_counts")


def es_numbers(es) -> dict:
    """CMA-ES's state as arrays: mean, step size sigma, covariance C, evolution paths p_c and
    p_sigma, and the counters (iterations, evaluations)."""
    return {"es_mean": np.asarray(es.mean, float), "es_sigma": np.asarray(float(es.sigma)),
            "es_C": np.asarray(es.sm.C, float), "es_pc": np.asarray(es.pc, float),
            "es_ps": np.asarray(getattr(es.adapt_sigma, "ps", np.zeros(0)), float),
            "es_counts": np.asarray([es.countiter, es.countevals], np.int64)}


def _jsonable_config(cfg) -> dict:
    """The search's settings as they read back from JSON (tuples as lists)."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def theta_to_regulation(theta, base: dict) -> dict | None:
    """The regulation values of ``theta`` given the task's (``base``):

        Thr_H = Thr_H0 * exp(theta_0),  Thr_L = Thr_L0 * exp(theta_1),
        Temp = Temp0 * exp(theta_2),    g = theta_3

    None where the rule is infeasible (Thr_L >= Thr_H)."""
    t = [float(v) for v in theta]
    reg = {"thr_high": base["thr_high"] * math.exp(t[0]), "thr_low": base["thr_low"] * math.exp(t[1]),
           "temp": base["temp"] * math.exp(t[2]), "slope_gain": t[3]}
    return reg if reg["thr_low"] < reg["thr_high"] else None


def lambda_from_scale(scale: float, conflict0: float, autonomy_loss0: float) -> float:
    """lambda = k * C0 / L_A0: k times the exchange rate that weighs the two objectives
    equally at the starting point (the calibrated study rule) on the training episodes."""
    if not autonomy_loss0 > 0:
        raise UserError(f"autonomy loss of the starting point is {autonomy_loss0}: lambda cannot be scaled by it")
    return float(scale) * conflict0 / autonomy_loss0


def episode_objectives(task: str, model: str, seed: int, steps: int, regulation: dict) -> dict:
    """One training episode (``task``: a task name or file): the adaptive rule with
    ``regulation`` in place of the task's values, the episode's step driven to its end with
    no log (the rows equal those the meta-prior environment gives under ``RegulatorRule``, and
    those of ``torobo-sim run``); returns its conflict, autonomy loss and free high-w share
    (``torobo_sim.analysis.objectives``)."""
    import torch

    from torobo_sim.analysis.objectives import autonomy, conflict
    from torobo_sim.runner.episode import build_episode

    torch.set_num_threads(1)
    overrides = {f"regulation.{k}": v for k, v in regulation.items()}
    ep = build_episode(task, model, policy="adaptive", seed=seed, steps=steps, overrides=overrides)
    ep.reset()
    rows = [ep.step() for _ in range(ep.total)]
    params = ep.task.regulation
    steps_ = {"phase": np.array([r["phase"] for r in rows]), "w": np.array([r["w"] for r in rows]),
              "excess_torque": np.array([r["excess_torque"] for r in rows]),
              "x_obs": np.stack([r["x_obs"] for r in rows])}
    a = autonomy(steps_, params.w_high, params.w_low)
    return {"conflict": conflict(steps_), "autonomy_loss": a["loss"], "free_high_share": a["free_high_share"]}


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """Everything that defines a search (the checkpoint resumes only the same one)."""
    task: str
    task_sha256: str
    models: tuple[str, ...]          # checkpoint paths
    model_sha256: tuple[str, ...]
    train_seeds: tuple[int, ...]
    steps: int
    budget: int                      # candidate evaluations (the starting point included)
    popsize: int
    seed: int                        # CMA-ES's
    lam: float | None                # lambda, or None: from lambda_scale
    lambda_scale: float | None
    version: str = __version__


def episode_means(episodes: list[dict]) -> dict:
    """A candidate's conflict, autonomy loss and free high-w share: each averaged over its
    training episodes."""
    from torobo_sim.analysis.objectives import mean_of

    return {q: mean_of(e[q] for e in episodes) for q in ("conflict", "autonomy_loss", "free_high_share")}


class PolicySearch:
    """One CMA-ES search; ``run()`` evaluates candidates until the budget is spent, then
    ``policy_document()`` is the policy file's content."""

    def __init__(self, config: SearchConfig, base_regulation: dict, checkpoint: Path, evaluate):
        """``evaluate(list of regulation dicts) -> list of lists of episode dicts`` runs the
        training episodes of each candidate (``ray_evaluator``)."""
        self.config, self.base, self.checkpoint, self.evaluate = config, dict(base_regulation), Path(checkpoint), evaluate
        self.history: list[dict] = []   # one entry per evaluated candidate
        self.lam = config.lam
        self.es = None

    # ---- scoring
    def score(self, episodes: list[dict]) -> tuple[float, dict]:
        """(J, the episode means) of a candidate."""
        from torobo_sim.analysis.objectives import MIN_SEGMENT, objective

        parts = episode_means(episodes)
        if parts["conflict"] is None or parts["autonomy_loss"] is None:
            raise UserError(f"task {self.config.task}: training episodes have no interaction or no free-generation "
                            f"segment of {MIN_SEGMENT} steps in {self.config.steps} steps: the objectives are undefined")
        return objective(parts["conflict"], parts["autonomy_loss"], self.lam), parts

    def _record(self, theta, reg, episodes):
        if reg is None:
            entry = {"theta": [float(v) for v in theta], "feasible": False, "objective": PENALTY}
        else:
            j, parts = self.score(episodes)
            entry = {"theta": [float(v) for v in theta], "feasible": True, "objective": j, **parts,
                     "regulation": reg}
        self.history.append(entry)
        return entry["objective"]

    # ---- checkpoint
    def save(self) -> None:
        """The checkpoint, atomically: the search as JSON and CMA-ES's state as arrays (.npz)."""
        import io

        state = {"format": CHECKPOINT_FORMAT, "config": dataclasses.asdict(self.config), "history": self.history,
                 "lam": self.lam}
        arrays = {"state": np.array(json.dumps(state, allow_nan=False))}
        if self.es is not None:
            arrays.update(es_numbers(self.es))
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        with atomic_write(self.checkpoint) as f:
            f.write(buf.getvalue())

    def load(self) -> bool:
        if not self.checkpoint.exists():
            return False
        try:
            with np.load(self.checkpoint, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
            state = json.loads(str(arrays["state"]))
            if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
                raise ValueError("format")
            history, lam = list(state["history"]), state["lam"]
        except Exception as e:  # noqa: BLE001 - any damage (or a pickle) is the same user-facing problem
            raise UserError(f"{self.checkpoint}: unreadable search checkpoint ({type(e).__name__}); remove it") from None
        if state.get("config") != _jsonable_config(self.config):
            raise UserError(f"{self.checkpoint}: checkpoint of a search with other settings; remove it to start anew")
        self.history, self.lam = history, lam
        if "es_mean" in arrays:
            self.es = self._replay(arrays)
        return True

    def _new_es(self):
        import cma

        cfg = self.config
        return cma.CMAEvolutionStrategy(list(X0), SIGMA0, {"seed": cfg.seed, "popsize": cfg.popsize,
                                                           "bounds": list(BOUNDS), "verbose": -9})

    def _replay(self, arrays: dict):
        """CMA-ES as it stood after the checkpoint's last generation: a new strategy from the
        same seed, told each recorded full generation again (``ask`` draws the same candidates,
        which are checked against the record), then compared with the stored numbers."""
        pop = self.config.popsize
        es = self._new_es()
        done = self.history[1:]
        try:
            for g in range(len(done) // pop):
                gen = done[g * pop:(g + 1) * pop]
                xs = es.ask()
                if not np.array_equal(np.asarray(xs, float), np.asarray([h["theta"] for h in gen], float)):
                    raise ValueError(f"generation {g + 1} does not replay")
                es.tell(xs, [float(h["objective"]) for h in gen])
            stored = {k: arrays[k] for k in ES_NUMBERS if k in arrays}
            now = es_numbers(es)
            if set(stored) != set(ES_NUMBERS) or not all(np.array_equal(stored[k], now[k]) for k in ES_NUMBERS):
                raise ValueError("CMA-ES state differs from the stored one")
        except (ValueError, KeyError, TypeError) as e:
            raise UserError(f"{self.checkpoint}: search checkpoint does not replay ({e}); remove it") from None
        return es

    # ---- the search
    def run(self, progress=None) -> None:
        cfg = self.config
        if not self.history:
            self.load()
        if progress is not None:
            progress.update(len(self.history))
        if not self.history:  # the starting point: the calibrated study rule (theta = 0)
            reg0 = theta_to_regulation(X0, self.base)
            [episodes] = self.evaluate([reg0])
            if self.lam is None:
                start = episode_means(episodes)
                self.lam = lambda_from_scale(cfg.lambda_scale, start["conflict"], start["autonomy_loss"])
            self._record(X0, reg0, episodes)
            self.save()
            if progress is not None:
                progress.update(1)
        if self.es is None:
            self.es = self._new_es()
        while len(self.history) < cfg.budget:
            xs = self.es.ask()[: cfg.budget - len(self.history)]
            regs = [theta_to_regulation(x, self.base) for x in xs]
            rng = np.random.get_state()  # CMA-ES draws from numpy's global generator: keep it as the
            results = self.evaluate([r for r in regs if r is not None])  # replay on resume sees it
            np.random.set_state(rng)
            it = iter(results)
            scores = [self._record(x, r, next(it) if r is not None else None) for x, r in zip(xs, regs)]
            if len(xs) == cfg.popsize:
                self.es.tell(xs, scores)
            self.save()
            if progress is not None:
                progress.update(len(xs))

    def best(self) -> dict:
        feasible = [h for h in self.history if h["feasible"]]
        return min(feasible, key=lambda h: h["objective"])

    def policy_document(self) -> dict:
        import cma

        cfg, best = self.config, self.best()
        reg = {k: best["regulation"][k] for k in LEARNED_FIELDS if k in best["regulation"]}
        start = self.history[0]
        return {
            "format": POLICY_FILE_FORMAT,
            "family": "the study's two-threshold rule with a trend term (docs/learned_policy.md)",
            "regulation": reg,
            "provenance": {
                "task": cfg.task, "task_sha256": cfg.task_sha256,
                "objective": "J = C + lambda * L_A (mean over training episodes; torobo_sim.analysis.objectives)",
                "lambda": self.lam, "lambda_scale": cfg.lambda_scale,
                "models": [Path(m).stem for m in cfg.models], "model_sha256": list(cfg.model_sha256),
                "training_seeds": list(cfg.train_seeds), "steps": cfg.steps, "budget": cfg.budget,
                "evaluations": len(self.history),
                "optimizer": OPTIMIZER.format(version=cma.__version__, sigma0=SIGMA0, bounds=list(BOUNDS),
                                              popsize=cfg.popsize),
                "seed": cfg.seed, "version": cfg.version,
                "theta": dict(zip(THETA_NAMES, best["theta"])),
                "best": {k: best[k] for k in ("objective", "conflict", "autonomy_loss", "free_high_share")},
                "start": {k: start.get(k) for k in ("objective", "conflict", "autonomy_loss", "free_high_share")},
            },
        }


def ray_evaluator(task: str, models, seeds, steps: int, address: str | None = None, num_cpus: int | None = None):
    """(evaluate, started): an ``evaluate`` for ``PolicySearch`` that runs every candidate's
    episodes (models x seeds) as Ray tasks of one CPU each, on Ray as ``runner.sweep.connect``
    finds it (a new local Ray of ``num_cpus``, or the cluster at ``address``); ``started``:
    this call started Ray (the caller shuts it down)."""
    import ray

    from torobo_sim.runner.sweep import connect

    started = connect(address, num_cpus)
    remote = ray.remote(num_cpus=1, max_retries=2)(episode_objectives)

    def evaluate(regulations: list[dict]) -> list[list[dict]]:
        refs = [[remote.remote(task, str(m), int(s), steps, reg) for m in models for s in seeds]
                for reg in regulations]
        return [ray.get(r) for r in refs]

    return evaluate, started


def search_config(task, models, train_seeds, steps, budget, popsize, seed, lam, lambda_scale) -> tuple[SearchConfig, dict]:
    """The checked SearchConfig of a search and the task's regulation values (one-line errors)."""
    from torobo_sim.env.task import load_task
    from torobo_sim.fileio import sha256_file

    protocol = load_task(task)
    if (lam is None) == (lambda_scale is None):
        raise UserError("lambda: give exactly one of lambda and lambda_scale")
    for name, v in (("lambda", lam), ("lambda_scale", lambda_scale)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise UserError(f"{name} = {v}: expected a finite number >= 0")
    if budget < 1 or popsize < 2:
        raise UserError(f"budget = {budget}, popsize = {popsize}: expected budget >= 1 and popsize >= 2")
    if steps < 2:
        raise UserError(f"steps = {steps}: expected at least 2")
    if not train_seeds or any(s < 0 for s in train_seeds):
        raise UserError(f"training seeds {list(train_seeds)}: expected one or more non-negative integers")
    cfg = SearchConfig(task=protocol.name, task_sha256=protocol.sha256, models=tuple(str(m) for m in models),
                       model_sha256=tuple(sha256_file(m) for m in models), train_seeds=tuple(int(s) for s in train_seeds),
                       steps=int(steps), budget=int(budget), popsize=int(popsize), seed=int(seed),
                       lam=None if lam is None else float(lam),
                       lambda_scale=None if lambda_scale is None else float(lambda_scale))
    return cfg, protocol.regulation.as_dict()


def write_policy(search: PolicySearch, out: Path, force: bool = False) -> Path:
    """The policy file, atomically; refuses to overwrite unless ``force``."""
    return write_json(check_output_path(out, force), search.policy_document())


def learn_policy(task, out, *, budget: int, models: str | None = None, train_seeds=TRAIN_SEEDS,
                 steps: int = TRAIN_STEPS, popsize: int = POPSIZE, seed: int = 0, lam: float | None = None,
                 lambda_scale: float | None = None, address: str | None = None, max_parallel: int | None = None,
                 force: bool = False) -> tuple[Path, dict]:
    """``torobo-sim learn-policy``: every check before Ray starts (the output, the task, the
    models of ``models`` (a glob; default the task's data's shipped ones), a damaged or
    foreign checkpoint), then the search on Ray (a new local Ray of ``max_parallel`` CPUs,
    shut down after, or the cluster at ``address``), resuming from ``OUT.ckpt``, and the
    policy file written. Returns (its path, its provenance)."""
    from tqdm import tqdm

    from torobo_sim.env.task import load_task, resolve_task
    from torobo_sim.fileio import refuse_same
    from torobo_sim.runner.experiment import find_models
    from torobo_sim.runner.sweep import ray_session

    out = check_output_path(Path(out), force)
    found = find_models(load_task(task), models)
    refuse_same(out, resolve_task(task), *found)
    if max_parallel is not None and max_parallel < 1:
        raise UserError(f"max_parallel {max_parallel}: expected a positive number of CPUs")
    cfg, base = search_config(task, found, train_seeds, steps, budget, popsize, seed, lam, lambda_scale)
    search = PolicySearch(cfg, base, Path(f"{out}.ckpt"), None)
    search.load()  # a damaged or foreign checkpoint is refused before Ray starts
    with ray_session(address, max_parallel):
        search.evaluate, _ = ray_evaluator(str(resolve_task(task)), found, train_seeds, cfg.steps, address=address,
                                           num_cpus=max_parallel)
        with tqdm(total=cfg.budget, desc="candidates", unit="cand") as bar:
            search.run(progress=bar)
    write_policy(search, out, force=force)
    return out, search.policy_document()["provenance"]

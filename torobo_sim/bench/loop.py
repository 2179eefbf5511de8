"""Closed-loop benchmark: wall time of Task 1 runs at the default ER settings, as a multiple of
real time (10 Hz: 3,000 steps are 300 s of interaction), on the CPUs the process may use
(``cpus``; pin it to one core with ``taskset -c 0`` for per-core figures).

- ``x_real_time``: one episode (``run_episode``), model pfsm_seed0, adaptive, seed 0, at the
  default settings (ER in float64), and ``x_real_time_float32`` the same episode with
  ``inference.precision = float32``, side by side;
- ``lockstep_x_real_time``: per-episode factor of B = 1, 4, 8 episodes run in lockstep
  (``run_lockstep``: B simulations, one batched ER call per step; the shipped models cycled,
  seed b; ER in float32, ``lockstep_precision``), and ``lockstep_episodes_x_real_time`` = B
  times it (episodes x real time per core); ``lockstep4_x_real_time`` is the B = 4 figure;
- ``precision_cost_ratio``: the precision-aware rule (``PRECISION_AWARE``: the sensory-precision
  estimate, the precision-weighted E_r and error regression, docs/method.md, section 8) against
  the study's rule, per network step (``precision_side_by_side``; the goal is at most 1.05);
- ``adaptation_cost_ratio``: online adaptation with its gate open at every step
  (``ADAPTATION_OPEN``: gate ``always``, docs/method.md, section 8, "Online adaptation") against
  the gate ``off``, per network step (``adaptation_side_by_side``; the goal is at most 1.5).

Both ratios come from ``side_by_side``: the same episode (ideal sensors) under each setting,
alternated ``SIDE_BY_SIDE_REPS`` times in one process after a warm-up run of each, each timed
over its network steps alone (``EpisodeResult.steps_s``; building the parts and closing the
log, where an adapted run scores its weights and writes its checkpoint, are once per run, not
per step): the median of the one over the median of the other.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

LOCKSTEP_PRECISION = "float32"  # the ER precision of the float32 episode and the lockstep figures
PRECISION_AWARE = {"regulation.precision_weighted": True, "inference.precision_weighted": True}
ADAPTATION_OPEN = {"inference.adapt_gate": "always"}  # the gate open at every step (its cost, not its constants)
SIDE_BY_SIDE_REPS = 5  # alternations of a side-by-side comparison (3 with --quick)


def side_by_side(settings: dict, steps: int, reps: int = SIDE_BY_SIDE_REPS, model=None) -> dict:
    """The same Task 1 episode under each of ``settings`` (name -> overrides; the first is the
    baseline), alternated ``reps`` times after one warm-up run of each (numba and the log
    writer compiled/loaded), each timed over its network steps (``EpisodeResult.steps_s``): the
    per-run wall times, their medians and ``ratio`` = median(second) / median(first)."""
    import statistics

    from torobo_sim import paths
    from torobo_sim.env.task import default_task
    from torobo_sim.runner.closed_loop import run_episode

    task = default_task()
    model = model or paths.MODELS_DIR / f"{task.data}_seed0.pt"
    walls = {name: [] for name in settings}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(reps + 1):
            for name, overrides in settings.items():
                res = run_episode(task, model, policy="adaptive", seed=0, steps=steps,
                                  out_path=Path(tmp) / f"{name}.mcap", force=True, overrides=overrides)
                if k:  # run 0 of each: the warm-up
                    walls[name].append(res.steps_s)
    med = {name: statistics.median(v) for name, v in walls.items()}
    base, other = list(settings)
    return {"steps": steps, "reps": reps, "walls_s": walls, "median_s": med, "ratio": med[other] / med[base]}


def precision_side_by_side(steps: int, reps: int = SIDE_BY_SIDE_REPS, model=None) -> dict:
    """The study's rule against the precision-aware rule (``side_by_side``)."""
    return side_by_side({"study": {}, "precision": PRECISION_AWARE}, steps, reps, model)


def adaptation_side_by_side(steps: int, reps: int = SIDE_BY_SIDE_REPS, model=None) -> dict:
    """The gate off against online adaptation with the gate open at every step (``side_by_side``)."""
    return side_by_side({"off": {}, "always": ADAPTATION_OPEN}, steps, reps, model)


def run(quick: bool = False) -> dict:
    import torch

    from torobo_sim import paths
    from torobo_sim.env.task import default_task
    from torobo_sim.runner.closed_loop import run_episode, run_lockstep

    torch.set_num_threads(1)
    steps = 300 if quick else 3000
    lock_steps = 100 if quick else 600
    task = default_task()
    model = paths.MODELS_DIR / f"{task.data}_seed0.pt"
    models = sorted(paths.MODELS_DIR.glob(f"{task.data}_seed*.pt"))
    f32 = {"inference.precision": LOCKSTEP_PRECISION}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_episode(task, model, policy="adaptive", seed=0, steps=steps,
                          out_path=Path(tmp) / "bench.mcap")
        wall = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_episode(task, model, policy="adaptive", seed=0, steps=steps, out_path=Path(tmp) / "f32.mcap",
                    overrides=f32)
        wall32 = time.perf_counter() - t0
        size = (Path(tmp) / "bench.mcap").stat().st_size
        lock = {}
        for B in (1, 4, 8):
            t0 = time.perf_counter()
            run_lockstep(task, [models[b % len(models)] for b in range(B)], list(range(B)),
                         [Path(tmp) / f"lock{B}_{b}.mcap" for b in range(B)], steps=lock_steps, overrides=f32)
            lock[str(B)] = (lock_steps / 10.0) / (time.perf_counter() - t0)
    sbs_steps, sbs_reps = (100, 3) if quick else (600, SIDE_BY_SIDE_REPS)
    prec = precision_side_by_side(sbs_steps, sbs_reps)
    adapt = adaptation_side_by_side(sbs_steps, sbs_reps)
    sim_s = steps / 10.0
    out = {"steps": steps, "cpus": len(os.sched_getaffinity(0)), "wall_s": wall, "real_time_s": sim_s,
           "x_real_time": sim_s / wall, "ms_per_step": 1e3 * wall / steps, "log_bytes": size,
           "switches": res.switches, "x_real_time_float32": sim_s / wall32, "ms_per_step_float32": 1e3 * wall32 / steps,
           "lockstep_precision": LOCKSTEP_PRECISION, "lockstep_steps": lock_steps, "lockstep_x_real_time": lock,
           "lockstep_episodes_x_real_time": {b: int(b) * x for b, x in lock.items()},
           "lockstep4_x_real_time": lock["4"], "precision_cost_ratio": prec["ratio"], "precision_side_by_side": prec,
           "adaptation_cost_ratio": adapt["ratio"], "adaptation_side_by_side": adapt}
    print(f"{task.name}, {steps} steps, model {model.name}, adaptive, default ER settings, {out['cpus']} CPU(s)")
    print(f"  wall {wall:.1f} s for {sim_s:.0f} s of interaction: {out['x_real_time']:.1f}x real time "
          f"({out['ms_per_step']:.1f} ms per step; goal >= 15x), log {size / 1e6:.1f} MB")
    print(f"  the same with ER in float32: {out['x_real_time_float32']:.1f}x real time "
          f"({out['ms_per_step_float32']:.1f} ms per step)")
    print(f"  lockstep, ER in {LOCKSTEP_PRECISION}, {lock_steps} steps: " + ", ".join(
        f"B={b} {x:.1f}x per episode ({int(b) * x:.1f} episodes x real time)" for b, x in lock.items())
          + " (goal: B=4 >= 8x per episode)")
    print(f"  precision-aware rule against the study's, {prec['steps']} steps, {prec['reps']} alternations: median "
          f"{prec['median_s']['precision']:.2f} s against {prec['median_s']['study']:.2f} s, ratio {prec['ratio']:.3f} "
          "(goal <= 1.05)")
    print(f"  online adaptation, gate open every step, against the gate off: median {adapt['median_s']['always']:.2f} s "
          f"against {adapt['median_s']['off']:.2f} s, ratio {adapt['ratio']:.3f} (goal <= 1.5)")
    return out

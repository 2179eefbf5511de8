"""The sweep engine on a local Ray of 2 CPUs against the same runs one after another.

N equal runs (Task 1, one model, adaptive, seeds 0..N-1, the same steps each) are run
(a) one after another in this process (``run_episode``) and (b) as one sweep on Ray
(``runner.sweep.execute``), side by side, repeated; medians. Ray's start-up is excluded: the
local Ray is started and its two workers warmed (imports, first run) before any timing. The
workers run at this process's niceness (Ray's default for workers is 15).

- ratio = wall(Ray, 2 CPUs) / wall(one after another); goal <= 0.6 (ideal 0.5);
- Ray's per-run overhead = the driver's submit-to-result time minus the task's own time in
  its worker (inputs written, episode, summary, log bytes); goal < 2 s;
- the sweep's per-run overhead = the same minus the episode's time alone;
- one run's episode time one after another and in parallel: on two free cores they are equal,
  on one free core the parallel one takes twice as long (the ratio then reaches 1).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

RATIO_GOAL = 0.6
OVERHEAD_GOAL_S = 2.0


def _plans(folder: Path, n: int, steps: int, seed0: int):
    from torobo_sim import paths
    from torobo_sim.env.task import default_task
    from torobo_sim.runner.sweep_spec import make_run

    protocol = default_task()
    model = paths.MODELS_DIR / "pfsm_seed0.pt"
    return [make_run(protocol, model, "adaptive", seed0 + i, steps, {}, folder / f"r{seed0 + i}.mcap")
            for i in range(n)]


def _sequential(plans) -> tuple[float, list[float]]:
    """(total wall, each run's episode time) of the runs one after another in this process."""
    from torobo_sim.runner.closed_loop import run_episode

    t0 = time.perf_counter()
    each = [run_episode(str(r.task_file), str(r.model), policy=r.policy, seed=r.seed, steps=r.steps,
                        out_path=r.out).wall_s for r in plans]
    return time.perf_counter() - t0, each


def run(quick: bool = False) -> dict:
    import ray
    import torch

    from torobo_sim.runner.sweep import execute

    torch.set_num_threads(1)
    n, steps, repeats = (2, 40, 1) if quick else (4, 200, 2)
    load_before = os.getloadavg()[0]
    # Ray runs its workers at niceness 15 by default (they yield to everything else); here they
    # run at this process's own niceness, so that both sides compete for the cores alike
    os.environ["RAY_worker_niceness"] = str(os.nice(0))
    from torobo_sim.runner.sweep import start_local_ray

    start_local_ray(2)  # on loopback only, like every Ray this project starts
    try:
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            warm = _plans(tmp / "warm", 2, 10, 1000)
            (tmp / "warm").mkdir()
            execute(warm, progress=False)          # both workers started and warmed
            _sequential(_plans(tmp / "warm", 1, 10, 2000))  # this process warmed
            seq, par, ray_over, sweep_over, seq_run, par_run = [], [], [], [], [], []
            for rep in range(repeats):
                folder = tmp / f"rep{rep}"
                folder.mkdir()
                plans = _plans(folder / "seq", n, steps, 0)
                (folder / "seq").mkdir()
                total, each = _sequential(plans)
                seq.append(total)
                seq_run += each
                plans = _plans(folder / "ray", n, steps, 0)
                (folder / "ray").mkdir()
                t0 = time.perf_counter()
                outcomes = execute(plans, max_parallel=2, progress=False)
                par.append(time.perf_counter() - t0)
                assert all(o.status == "done" for o in outcomes), [o.message for o in outcomes]
                ray_over += [o.latency_s - o.task_s for o in outcomes]
                sweep_over += [o.latency_s - o.wall_s for o in outcomes]
                par_run += [o.wall_s for o in outcomes]
    finally:
        ray.shutdown()
    out = {"runs": n, "steps": steps, "repeats": repeats, "cpus": 2, "machine_cores": os.cpu_count(),
           "sequential_s": statistics.median(seq), "ray_s": statistics.median(par),
           "ratio": statistics.median(p / s for p, s in zip(par, seq)), "ratio_goal": RATIO_GOAL,
           "ray_overhead_per_run_s": statistics.median(ray_over),
           "sweep_overhead_per_run_s": statistics.median(sweep_over), "overhead_goal_s": OVERHEAD_GOAL_S,
           # one run's episode time alone and beside the other worker: twice as long when the
           # two workers shared one free core
           "episode_s_one_after_another": statistics.median(seq_run), "episode_s_in_parallel": statistics.median(par_run),
           "worker_niceness": os.nice(0), "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
           "note": "shared 2-core machine: other jobs ran at the same time (load_average_1min: before, after); "
                   "the timings are side by side in one run"}
    print(f"{n} runs x {steps} steps, median of {repeats}: one after another {out['sequential_s']:.1f} s, "
          f"Ray on 2 CPUs {out['ray_s']:.1f} s, ratio {out['ratio']:.2f} (goal <= {RATIO_GOAL})")
    print(f"per-run overhead, start-up excluded: Ray {out['ray_overhead_per_run_s']:.3f} s, "
          f"sweep (Ray + inputs, summary, log bytes) {out['sweep_overhead_per_run_s']:.3f} s (goal < {OVERHEAD_GOAL_S} s)")
    return out

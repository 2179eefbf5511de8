"""Closed-loop benchmark: wall time of a Task 1 run for one model at the default ER settings,
as a multiple of real time (10 Hz: 3,000 steps are 300 s of interaction)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path


def run(quick: bool = False) -> dict:
    import torch

    from torobo_sim import paths
    from torobo_sim.runner.closed_loop import run_episode

    torch.set_num_threads(1)
    steps = 300 if quick else 3000
    model = paths.MODELS_DIR / "pfsm_seed0.pt"
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = run_episode("task1", model, policy="adaptive", seed=0, steps=steps,
                          out_path=Path(tmp) / "bench.mcap")
        wall = time.perf_counter() - t0
        size = (Path(tmp) / "bench.mcap").stat().st_size
    sim_s = steps / 10.0
    out = {"steps": steps, "wall_s": wall, "real_time_s": sim_s, "x_real_time": sim_s / wall,
           "ms_per_step": 1e3 * wall / steps, "log_bytes": size, "switches": res.switches}
    print(f"Task 1, {steps} steps, model {model.name}, adaptive, default ER settings, one core")
    print(f"  wall {wall:.1f} s for {sim_s:.0f} s of interaction: {out['x_real_time']:.1f}x real time "
          f"({out['ms_per_step']:.1f} ms per step; goal >= 4x), log {size / 1e6:.1f} MB")
    return out

"""``torobo-sim bench interact``: the rate ``interact`` keeps with MuJoCo's viewer open and the
scripted hand pushing (``interact --scripted-hand``), paced to the wall clock as a session is.
Needs a display; on a machine without one run it under ``xvfb-run -a`` (software OpenGL: the
slowest renderer, the case that matters on a machine without a GPU).

Per ER precision (float64, the default numerics, and float32), one session of the default
task with model pfsm_seed0, the adaptive policy, seed 0:

- ``achieved_hz``: network steps per second of wall time from step ``WARMUP`` to the last
  (the goal: 10 Hz, the network rate; pacing never runs ahead of it);
- ``median_step_ms``, ``p95_step_ms``: the wall time between consecutive steps;
- ``late_fraction``: the share of steps that took longer than ``LATE`` network periods;

and the display, ``MUJOCO_GL`` and the CPUs.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

NETWORK_HZ = 10.0
WARMUP = 10  # steps not counted: the viewer's window opening, the first frames, numba's first calls
LATE = 1.5  # a step later than 1.5 network periods (150 ms) is late
PRECISIONS = ("float64", "float32")


def session_rate(task, model, precision: str, steps: int, out: Path) -> dict:
    """One paced session with the viewer and the scripted hand; its step-to-step wall times."""
    from torobo_sim.runner.interact import run_interactive

    stamps = []
    res = run_interactive(task, model, out, steps=steps, force=True, scripted_hand=True, realtime=True,
                          on_step=lambda t, _viewer, _sim: stamps.append(time.perf_counter()),
                          overrides={"inference.precision": precision})
    dt = np.diff(np.asarray(stamps[WARMUP:]))
    return {"steps": res.steps, "ended": res.ended, "achieved_hz": float(len(dt) / dt.sum()),
            "median_step_ms": float(1e3 * np.median(dt)), "p95_step_ms": float(1e3 * np.percentile(dt, 95)),
            "late_fraction": float(np.mean(dt > LATE / NETWORK_HZ))}


def run(quick: bool = False) -> dict:
    from torobo_sim import paths
    from torobo_sim.env.task import default_task
    from torobo_sim.runner.interact import require_display

    require_display()
    task = default_task()
    model = paths.MODELS_DIR / f"{task.data}_seed0.pt"
    steps = 60 if quick else 300
    out = {"task": task.name, "model": model.name, "steps": steps, "goal_hz": NETWORK_HZ,
           "display": os.environ.get("DISPLAY", ""), "mujoco_gl": os.environ.get("MUJOCO_GL", ""),
           "cpus": len(os.sched_getaffinity(0))}
    with tempfile.TemporaryDirectory() as tmp:
        for prec in PRECISIONS:
            out[prec] = session_rate(task, model, prec, steps, Path(tmp) / f"{prec}.mcap")
    out["keeps_goal"] = all(out[p]["achieved_hz"] >= 0.97 * NETWORK_HZ for p in PRECISIONS)
    print(f"interact, {task.name}, model {model.name}, scripted hand, viewer on DISPLAY={out['display']}, "
          f"{steps} steps per session, paced to {NETWORK_HZ:g} Hz:")
    for prec in PRECISIONS:
        r = out[prec]
        print(f"  ER {prec}: {r['achieved_hz']:.2f} Hz (median step {r['median_step_ms']:.0f} ms, p95 "
              f"{r['p95_step_ms']:.0f} ms, {100 * r['late_fraction']:.0f} % of steps later than "
              f"{1e3 * LATE / NETWORK_HZ:.0f} ms)")
    return out

"""One side of ``bench kernel``: run as a script (``python kernel_worker.py TREE --out FILE``)
with ``PYTHONPATH=TREE``, so that it times the ``torobo_sim`` of that source tree, which may be
an earlier revision. It uses only calls that revision also has (``FastWindow.optimise``,
``run_episode``, ``EpisodeResult.steps_s``) and writes its figures as JSON:

- ``iteration_ms``: one ER iteration per precision the tree has (``inference.PRECISIONS``;
  the median over ``--reps`` of 50 iterations on the window of ``bench pvrnn``: model
  pfsm_seed0, 100 steps, seed 0);
- ``episode_steps_s``: one episode of the default task (Task 1) of ``--steps`` network steps
  (adaptive, seed 0), its step loop's seconds, per precision, and ``episode_er_s`` the part of
  them spent in the ER kernel (``FastWindow.optimise``, timed around each call).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _fast_window(FastWindow, m64, T: int, numerics):
    """``FastWindow`` for one of ``inference.PRECISIONS``' values: a float type (earlier trees)
    or a ``Numerics`` (dtype, fast_exp)."""
    return FastWindow(m64, T, *numerics) if isinstance(numerics, tuple) else FastWindow(m64, T, numerics)


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("tree")
    p.add_argument("--out", required=True)
    p.add_argument("--reps", type=int, default=7)
    p.add_argument("--steps", type=int, default=600)
    args = p.parse_args()
    tree = Path(args.tree).resolve()
    import numpy as np
    import torch

    import torobo_sim
    if Path(torobo_sim.__file__).resolve().parents[1] != tree:
        print(f"kernel_worker: imported torobo_sim from {torobo_sim.__file__}, not from {tree}", file=sys.stderr)
        return 2
    from torobo_sim.env.task import default_task
    from torobo_sim.motion.primitives import render_cycles, sample_pfsm
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.pvrnn.fast import FastWindow
    from torobo_sim.pvrnn.inference import PRECISIONS
    from torobo_sim.runner.closed_loop import run_episode

    torch.set_num_threads(1)
    model_path = tree / "models" / "pfsm_seed0.pt"
    model, _ = load_model(model_path)
    m64 = model.double()
    rng = np.random.default_rng(0)
    T, n_it = 100, 50
    a = rng.normal(0, 0.3, (T, 12)); eps = rng.normal(size=(T, 6))
    x = render_cycles(sample_pfsm(5, rng))[:T]
    st = [np.zeros(60), np.zeros(60), np.zeros(30), np.zeros(30)]
    out = {"tree": str(tree), "iteration_ms": {}, "episode_steps_s": {}, "steps": args.steps}
    aa = a.copy()
    for prec in PRECISIONS:
        fast = _fast_window(FastWindow, m64, T, PRECISIONS[prec])
        times = []
        for r in range(args.reps + 1):  # the first compiles
            aa[:] = a
            t = time.perf_counter()
            fast.optimise(aa, eps, x, st, False, (1.0, 1.0), n_it, 0.03)
            if r:
                times.append((time.perf_counter() - t) / n_it * 1e3)
        out["iteration_ms"][prec] = statistics.median(times)
    er_s = [0.0]
    optimise = FastWindow.optimise

    def timed_optimise(self, *a, **k):
        t = time.perf_counter()
        try:
            return optimise(self, *a, **k)
        finally:
            er_s[0] += time.perf_counter() - t
    FastWindow.optimise = timed_optimise
    out["episode_er_s"] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for prec in PRECISIONS:
            er_s[0] = 0.0
            res = run_episode(default_task(), model_path, policy="adaptive", seed=0, steps=args.steps,
                              out_path=os.path.join(tmp, f"{prec}.mcap"), force=True,
                              overrides={"inference.precision": prec})
            out["episode_steps_s"][prec] = res.steps_s
            out["episode_er_s"][prec] = er_s[0]
    Path(args.out).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

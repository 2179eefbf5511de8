"""One side of ``bench kernel``: run as a script (``python kernel_worker.py TREE``) with
``PYTHONPATH=TREE``, so that it times the ``torobo_sim`` of that source tree, which may be an
earlier revision. It uses only calls that revision also has (``FastWindow.optimise``,
``run_episode``, ``EpisodeResult.steps_s``).

It stays up and answers one request at a time, so that ``bench kernel`` can alternate the two
trees measurement by measurement: each line on stdin is a JSON request, each answer one JSON
line on stdout (the first line, before any request, names the tree's precisions,
``inference.PRECISIONS``); end of input ends it. Requests:

- ``{"iteration": PRECISION}``: one ER iteration, in ms: 50 iterations on the window of ``bench
  pvrnn`` (model pfsm_seed0, 100 steps, seed 0), from the same start each time, divided by 50;
  answered ``{"ms": ...}``;
- ``{"episode": PRECISION, "steps": N}``: one episode of the default task (Task 1) of N network
  steps (adaptive, seed 0); answered ``{"steps_s": ..., "er_s": ...}``, its step loop's seconds
  and the part of them spent in the ER kernel (``FastWindow.optimise``, timed around each call).

Anything the tree prints goes to stderr (file descriptor 1 is pointed there): stdout carries the
answers only.
"""

from __future__ import annotations

import argparse
import json
import os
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
    args = p.parse_args()
    tree = Path(args.tree).resolve()
    answers = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)  # whatever the tree prints, from Python or from C (MuJoCo's warnings), goes to stderr
    sys.stdout = sys.stderr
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
    m64 = load_model(model_path)[0].double()
    rng = np.random.default_rng(0)
    T, n_it = 100, 50
    a = rng.normal(0, 0.3, (T, 12)); eps = rng.normal(size=(T, 6))
    x = render_cycles(sample_pfsm(5, rng))[:T]
    st = [np.zeros(60), np.zeros(60), np.zeros(30), np.zeros(30)]
    aa = a.copy()
    windows = {}
    er_s = [0.0]
    optimise = FastWindow.optimise

    def timed_optimise(self, *a, **k):
        t = time.perf_counter()
        try:
            return optimise(self, *a, **k)
        finally:
            er_s[0] += time.perf_counter() - t

    def iteration(prec: str) -> dict:
        if prec not in windows:
            windows[prec] = _fast_window(FastWindow, m64, T, PRECISIONS[prec])
        aa[:] = a
        t = time.perf_counter()
        optimise(windows[prec], aa, eps, x, st, False, (1.0, 1.0), n_it, 0.03)
        return {"ms": (time.perf_counter() - t) / n_it * 1e3}

    def episode(prec: str, steps: int, tmp: str) -> dict:
        er_s[0] = 0.0
        FastWindow.optimise = timed_optimise
        try:
            res = run_episode(default_task(), model_path, policy="adaptive", seed=0, steps=steps,
                              out_path=os.path.join(tmp, f"{prec}.mcap"), force=True,
                              overrides={"inference.precision": prec})
        finally:
            FastWindow.optimise = optimise
        return {"steps_s": res.steps_s, "er_s": er_s[0]}

    def answer(obj) -> None:
        answers.write(json.dumps(obj) + "\n")
        answers.flush()

    answer({"tree": str(tree), "precisions": list(PRECISIONS)})
    with tempfile.TemporaryDirectory() as tmp:
        for line in sys.stdin:
            req = json.loads(line)
            answer(iteration(req["iteration"]) if "iteration" in req else episode(req["episode"], req["steps"], tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())

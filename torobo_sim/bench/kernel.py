"""``bench kernel``: the fast path of this tree against that of an earlier revision
(``BEFORE``), side by side in one run, with this core's probed peak.

Both trees are timed by ``kernel_worker.py`` in their own processes (``PYTHONPATH`` = the tree;
the earlier one exported from git into a temporary folder), alternated: ``ROUNDS`` rounds of
before, after, after the first round of each (numba's compile and cache) is dropped. Each
worker times one ER iteration per precision and one Task 1 episode per precision, and the
episode's time outside the ER kernel (``kernel_worker``'s doc). The figures are the medians over the rounds, and
``after / before`` ratios of those medians; the ER iteration's efficiency is its GFLOP/s
(``roofline.er_iteration_macs``) over ``roofline.fma_peak`` in that precision, probed in this
process once per round (the median), and its fraction of the multiply-then-add roof probed
beside it. ``rounds_raw`` keeps every round's figures.

Give it a core of its own (``taskset -c 0 torobo-sim bench kernel``, other jobs on the other
cores): measured on a core time-shared with another job, the other job's slices evict the L1
cache that the after-kernel's weights are meant to stay in, and its lead over the before-kernel
reversed.

``BEFORE`` is the last revision before the vector matrix-vector product (``pvrnn/simd.py``) and
the float32 storage of float32-valued weights (``fast.Weights.from_model``).
"""

from __future__ import annotations

import io
import json
import os
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

BEFORE = "7a2a262"
ROUNDS = 5            # measured rounds (2 with --quick), after one warm-up round
EPISODE_STEPS = 600   # network steps of the timed episode (200 with --quick); 100 free steps, then Task 1's interaction
WORKER = Path(__file__).with_name("kernel_worker.py")


def export(rev: str, dest: Path) -> Path:
    """The source tree of git revision ``rev`` (``git archive``) in ``dest``."""
    from torobo_sim.errors import UserError
    from torobo_sim.paths import ROOT

    try:
        tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        err = getattr(e, "stderr", b"") or b""
        raise UserError(f"bench kernel: cannot export revision {rev} from {ROOT}: "
                        f"{err.decode(errors='replace').strip() or e}") from None
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(dest, filter="data")
    return dest


def _worker(tree: Path, out: Path, reps: int, steps: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), TOROBO_SIM_ROOT=str(tree))
    subprocess.run([sys.executable, str(WORKER), str(tree), "--out", str(out), "--reps", str(reps),
                    "--steps", str(steps)], check=True, env=env, cwd=tree)
    return json.loads(out.read_text())


def run(quick: bool = False, before: str = BEFORE) -> dict:
    import numpy as np

    from torobo_sim.bench import roofline
    from torobo_sim.env.task import default_task
    from torobo_sim.paths import ROOT
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.pvrnn.inference import PRECISIONS
    from torobo_sim.robot.model import NETWORK_DT

    rounds, steps, reps = (2, 200, 3) if quick else (ROUNDS, EPISODE_STEPS, 7)
    config = load_model(ROOT / "models" / "pfsm_seed0.pt")[0].config
    macs = roofline.er_iteration_macs(config, 100)["total"]
    task = default_task()  # the timed episode's task: its ER's iterations per step and window
    inference = task.inference
    episode_macs = roofline.er_iteration_macs(config, inference.window)["total"]
    figures = {"before": [], "after": []}
    peaks = {"float64": [], "float32": []}  # by float type: a precision's peak is its dtype's
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"before": export(before, Path(tmp) / "before"), "after": ROOT}
        for k in range(rounds + 1):
            for side, tree in trees.items():
                res = _worker(tree, Path(tmp) / f"{side}.json", reps, steps)
                if k:
                    figures[side].append(res)
            if k:
                for dt in peaks:
                    peaks[dt].append(roofline.fma_peak(getattr(np, dt)))
            print(f"  round {k}/{rounds}" + (" (warm-up)" if not k else ""), flush=True)
    med = statistics.median
    out = {"before_revision": before, "rounds": rounds, "episode_steps": steps, "cpu": roofline.cpu(),
           "macs_per_iteration": macs, "peak_gflops": {p: med(r["peak_gflops"] for r in v) for p, v in peaks.items()},
           "peak_width_bits": {p: max(r["width_bits"] for r in v) for p, v in peaks.items()},
           "mul_add_roof_gflops": {p: med(r["mul_add_gflops"] for r in v) for p, v in peaks.items()},
           "peak_dtype": {p: n.dtype.__name__ for p, n in PRECISIONS.items()},
           "episode_er": {"task": task.name, "iterations_per_step": inference.iterations,
                          "window": inference.window, "macs_per_iteration": episode_macs}}
    for side in ("before", "after"):
        f = figures[side]
        s = {"iteration_ms": {}, "fraction_of_peak": {}, "fraction_of_mul_add_roof": {}, "gflops": {},
             "episode_x_real_time": {}, "episode_ms_per_step": {}, "episode_outside_er_ms_per_step": {}}
        for prec in f[0]["iteration_ms"]:  # the precisions that tree has
            ms, dt = med(r["iteration_ms"][prec] for r in f), out["peak_dtype"][prec]
            eff = roofline.efficiency(macs, ms / 1e3, out["peak_gflops"][dt], out["mul_add_roof_gflops"][dt])
            s["iteration_ms"][prec] = ms
            s["gflops"][prec] = eff["gflops"]
            s["fraction_of_peak"][prec] = eff["fraction_of_peak"]
            s["fraction_of_mul_add_roof"][prec] = eff["fraction_of_mul_add_roof"]
            s["episode_x_real_time"][prec] = med(steps * NETWORK_DT / r["episode_steps_s"][prec] for r in f)
            s["episode_ms_per_step"][prec] = med(1e3 * r["episode_steps_s"][prec] / steps for r in f)
            s["episode_outside_er_ms_per_step"][prec] = med(
                1e3 * (r["episode_steps_s"][prec] - r["episode_er_s"][prec]) / steps for r in f)
        out[side] = s
    out["rounds_raw"] = {side: [{k: v for k, v in r.items() if k != "tree"} for r in f] for side, f in figures.items()}
    b, a = out["before"], out["after"]
    out["ratio"] = {
        "iteration_before_over_after": {p: b["iteration_ms"][p] / a["iteration_ms"][p]
                                        for p in a["iteration_ms"] if p in b["iteration_ms"]},
        "episode_after_over_before_float64": {p: a["episode_x_real_time"][p] / b["episode_x_real_time"]["float64"]
                                              for p in a["episode_x_real_time"]},
        # a precision the earlier tree lacks, against float64 of the same tree (side by side in this run)
        "iteration_float64_over": {p: a["iteration_ms"]["float64"] / a["iteration_ms"][p] for p in a["iteration_ms"]},
    }
    for side in ("before", "after"):
        s = out[side]
        print(f"  {side}: ER iteration " + ", ".join(
            f"{p} {ms:.3f} ms ({100 * s['fraction_of_peak'][p]:.1f} % of peak)" for p, ms in s["iteration_ms"].items())
            + "; Task 1 episode " + ", ".join(f"{p} {x:.2f}x real time" for p, x in s["episode_x_real_time"].items()))
    return out

"""``bench kernel``: the fast path of this tree against that of an earlier revision
(``BEFORE``), side by side in one run, with this core's probed peak.

Each tree is timed by its own ``kernel_worker.py`` process (``PYTHONPATH`` = the tree; the
earlier one exported from git into a temporary folder), both up for the whole run, so that the
two can be alternated measurement by measurement: within each of ``ROUNDS`` rounds, for each
precision, ``reps`` ER-iteration timings of each tree in turn (before, after, before, after, ...),
then one Task 1 episode of each tree per precision, each after the other; the trees' order
flips from one round to the next. A warm-up request of each kind per tree and precision
(numba's compile and cache) comes first and is dropped. The figures are medians (the
iteration's over all its timings, the episode's over the rounds), and each ``after / before``
ratio is the median of the ratios of the measurements paired in time (an iteration timing with
the other tree's next to it, an episode with the other tree's of the same round): this core's
speed drifts in phases of tens of seconds, which a pair a fraction of a second apart shares and
two medians taken minutes apart need not. The ER iteration's efficiency is its GFLOP/s
(``roofline.er_iteration_macs``) over ``roofline.fma_peak`` in that precision, probed in this
process once per round (the median), and its fraction of the multiply-then-add roof probed
beside it. ``rounds_raw`` keeps every measurement.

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
ROUNDS = 7            # measured rounds (2 with --quick), after the warm-up
WARM_UP_STEPS = 20    # network steps of each warm-up episode
ITERATION_TIMINGS = 15  # per round, tree and precision (3 with --quick), each of 50 ER iterations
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


class _Worker:
    """The ``kernel_worker.py`` of one tree, up for the whole run: ``ask(**request)`` sends one
    request and returns its answer (``kernel_worker``'s doc)."""

    def __init__(self, tree: Path):
        env = dict(os.environ, PYTHONPATH=str(tree), TOROBO_SIM_ROOT=str(tree))
        self.tree = tree
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(tree)], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env, cwd=tree)
        self.precisions = self._answer()["precisions"]

    def ask(self, **request) -> dict:
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        return self._answer()

    def _answer(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"bench kernel: the worker of {self.tree} ended (exit status {self.proc.wait()})")
        return json.loads(line)

    def close(self) -> None:
        """End of input ends the worker (after the request in hand, if any: a minute at most)."""
        if self.proc.stdin:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def run(quick: bool = False, before: str = BEFORE) -> dict:
    import numpy as np

    from torobo_sim.bench import roofline
    from torobo_sim.env.task import default_task
    from torobo_sim.paths import ROOT
    from torobo_sim.pvrnn.checkpoint import load_model
    from torobo_sim.pvrnn.inference import PRECISIONS
    from torobo_sim.robot.model import NETWORK_DT

    rounds, steps, reps = (2, 200, 3) if quick else (ROUNDS, EPISODE_STEPS, ITERATION_TIMINGS)
    config = load_model(ROOT / "models" / "pfsm_seed0.pt")[0].config
    macs = roofline.er_iteration_macs(config, 100)["total"]
    task = default_task()  # the timed episode's task: its ER's iterations per step and window
    inference = task.inference
    episode_macs = roofline.er_iteration_macs(config, inference.window)["total"]
    peaks = {"float64": [], "float32": []}  # by float type: a precision's peak is its dtype's
    raw = {"before": [], "after": []}  # per round: each measurement
    with tempfile.TemporaryDirectory() as tmp:
        trees = {"before": export(before, Path(tmp) / "before"), "after": ROOT}
        workers = {}
        try:
            for side, tree in trees.items():
                workers[side] = _Worker(tree)
            precs = {side: w.precisions for side, w in workers.items()}
            for side, w in workers.items():  # warm-up: numba's compile and cache, dropped
                for p in precs[side]:
                    w.ask(iteration=p)
                    w.ask(episode=p, steps=WARM_UP_STEPS)
            print("  warm-up done", flush=True)
            every = list(dict.fromkeys(precs["after"] + precs["before"]))
            for k in range(rounds):
                order = ["before", "after"] if k % 2 == 0 else ["after", "before"]
                rnd = {side: {"iteration_ms": {p: [] for p in precs[side]}, "episode_steps_s": {},
                              "episode_er_s": {}} for side in workers}
                for p in every:
                    for _ in range(reps):
                        for side in order:
                            if p in precs[side]:
                                rnd[side]["iteration_ms"][p].append(workers[side].ask(iteration=p)["ms"])
                for p in every:
                    for side in order:
                        if p in precs[side]:
                            e = workers[side].ask(episode=p, steps=steps)
                            rnd[side]["episode_steps_s"][p], rnd[side]["episode_er_s"][p] = e["steps_s"], e["er_s"]
                for dt in peaks:
                    peaks[dt].append(roofline.fma_peak(getattr(np, dt)))
                for side in workers:
                    raw[side].append(rnd[side])
                print(f"  round {k + 1}/{rounds}", flush=True)
        finally:
            for w in workers.values():
                w.close()
    med = statistics.median
    out = {"before_revision": before, "rounds": rounds, "iterations_timed_per_round": reps, "episode_steps": steps,
           "pairing": "alternated measurement by measurement; ratios are medians of paired ratios",
           "cpu": roofline.cpu(), "macs_per_iteration": macs,
           "peak_gflops": {p: med(r["peak_gflops"] for r in v) for p, v in peaks.items()},
           "peak_width_bits": {p: max(r["width_bits"] for r in v) for p, v in peaks.items()},
           "mul_add_roof_gflops": {p: med(r["mul_add_gflops"] for r in v) for p, v in peaks.items()},
           "peak_dtype": {p: n.dtype.__name__ for p, n in PRECISIONS.items()},
           "episode_er": {"task": task.name, "iterations_per_step": inference.iterations,
                          "window": inference.window, "macs_per_iteration": episode_macs}}
    for side in ("before", "after"):
        f = raw[side]
        s = {"iteration_ms": {}, "fraction_of_peak": {}, "fraction_of_mul_add_roof": {}, "gflops": {},
             "episode_x_real_time": {}, "episode_ms_per_step": {}, "episode_outside_er_ms_per_step": {}}
        for prec in precs[side]:  # the precisions that tree has
            ms, dt = med(t for r in f for t in r["iteration_ms"][prec]), out["peak_dtype"][prec]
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
    out["rounds_raw"] = raw
    b, a = raw["before"], raw["after"]
    pairs = lambda p: [tb / ta for rb, ra in zip(b, a)  # noqa: E731 - each timing with the other tree's beside it
                       for tb, ta in zip(rb["iteration_ms"][p], ra["iteration_ms"][p])]
    out["ratio"] = {
        "iteration_before_over_after": {p: med(pairs(p)) for p in precs["after"] if p in precs["before"]},
        "episode_after_over_before_float64": {p: med(rb["episode_steps_s"]["float64"] / ra["episode_steps_s"][p]
                                                     for rb, ra in zip(b, a)) for p in precs["after"]},
        # a precision the earlier tree lacks, against float64 of the same tree (round by round)
        "iteration_float64_over": {p: med(med(r["iteration_ms"]["float64"]) / med(r["iteration_ms"][p]) for r in a)
                                   for p in precs["after"]},
    }
    for side in ("before", "after"):
        s = out[side]
        print(f"  {side}: ER iteration " + ", ".join(
            f"{p} {ms:.3f} ms ({100 * s['fraction_of_peak'][p]:.1f} % of peak)" for p, ms in s["iteration_ms"].items())
            + "; Task 1 episode " + ", ".join(f"{p} {x:.2f}x real time" for p, x in s["episode_x_real_time"].items()))
    return out

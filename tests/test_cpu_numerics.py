"""The same run logs the same numbers on every x86-64 CPU with AVX2, with or without AVX-512
(docs/closed_loop.md, "The same numbers on every CPU"). numpy 2 computes float64 exp, log,
arctanh and most of its other transcendental functions with AVX-512 code of its own where the
CPU has it, and with libm's elsewhere; the closed loop takes them from ``torobo_sim.numerics``
(libm, element by element) instead. Before that, the golden test failed on an AVX-512 Xeon."""

import hashlib
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torobo_sim import numerics, paths

# numpy's float64 functions whose AVX-512 code gives other last bits than libm's
# (measured on numpy 2.4: everything here but sin, cos, sqrt and tanh, which agree)
CPU_DEPENDENT = ("exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "logaddexp", "logaddexp2", "power",
                 "float_power", "sinh", "cosh", "arcsinh", "arccosh", "arctanh", "tan", "arctan", "arctan2",
                 "arcsin", "arccos", "cbrt")
# the modules whose numbers feed the next step: everything a run's step goes through
LOOP_MODULES = ("motion/*.py", "robot/*.py", "human/*.py", "env/*.py", "pvrnn/*.py", "gym/*.py", "runner/*.py",
                "policies.py", "regime.py", "datasets.py")
# ... less the ones that draw, train or measure beside the loop, never in it
NOT_IN_THE_LOOP = {"robot/drawing.py", "robot/figures.py", "env/characterize.py", "pvrnn/train.py"}


def test_the_helpers_are_libms_numbers_element_by_element():
    rng = np.random.default_rng(0)
    x = rng.uniform(-30, 30, (50, 41))
    p = np.abs(x) + 1e-9
    t = np.tanh(x / 10)
    for ours, libm, arg in ((numerics.exp, math.exp, x), (numerics.log, math.log, p), (numerics.arctanh, math.atanh, t)):
        got = ours(arg)
        assert got.shape == arg.shape and got.dtype == np.float64
        want = np.array([libm(v) for v in arg.ravel()]).reshape(arg.shape)
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), ours.__name__  # bit for bit


def test_the_helpers_meet_the_edges_as_numpy_does():
    edges = np.array([0.0, -0.0, 1000.0, -1000.0, np.inf, -np.inf, np.nan, 1.0, -1.0, 2.0, -3.0, 1e-320])
    with np.errstate(all="ignore"):
        for ours, theirs in ((numerics.exp, np.exp), (numerics.log, np.log), (numerics.arctanh, np.arctanh)):
            np.testing.assert_array_equal(ours(edges), theirs(edges), err_msg=ours.__name__)
    assert numerics.exp(0.5).shape == () and numerics.exp([]).shape == (0,)


def test_the_loop_calls_none_of_numpys_cpu_dependent_functions():
    pattern = re.compile(r"\bnp\.(" + "|".join(CPU_DEPENDENT) + r")\b")
    root = paths.ROOT / "torobo_sim"
    files = {f for g in LOOP_MODULES for f in root.glob(g)}
    assert len(files) > 40  # the globs still find the loop
    found = [f"{f.relative_to(root)}:{i}: {line.strip()}" for f in sorted(files)
             if str(f.relative_to(root)) not in NOT_IN_THE_LOOP
             for i, line in enumerate(f.read_text().splitlines(), 1) if pattern.search(line)]
    assert found == [], "use torobo_sim.numerics (libm) instead:\n" + "\n".join(found)


_RUN = """
import hashlib, sys, numpy as np
from torobo_sim import paths
from torobo_sim.logs.reader import read_run
from torobo_sim.runner.closed_loop import run_episode
over = {"sensor.dropout": 0.3, "sensor.precision_log": True, "regulation.precision_weighted": True,
        "inference.precision_weighted": True}
run_episode("task1", paths.MODELS_DIR / "pfsm_seed1.pt", policy="adaptive", seed=1, steps=120, out_path=sys.argv[1],
            log_transforms=False, overrides=over)
log = read_run(sys.argv[1])
h = hashlib.sha256()
for k in sorted(log.steps):
    a = np.asarray(log.steps[k])
    if a.dtype.kind in "fiub":
        h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""


def _avx512_numpy() -> bool:
    from numpy._core._multiarray_umath import __cpu_features__

    return bool(__cpu_features__.get("X86_V4"))


@pytest.mark.skipif(not _avx512_numpy(), reason="numpy has no AVX-512 code to turn off on this CPU")
def test_an_episode_logs_the_same_numbers_with_numpys_avx512_code_turned_off(tmp_path):
    """An adaptive, precision-aware Task 1 episode with dropped readings: the step records
    hash the same with numpy's AVX-512 code on (this CPU's) and off (a CPU without it)."""
    digests = []
    for i, off in enumerate(("", "X86_V4")):
        env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": off}
        out = subprocess.run([sys.executable, "-c", _RUN, str(tmp_path / f"{i}.mcap")], env=env, capture_output=True,
                             text=True, timeout=600)
        assert out.returncode == 0, out.stderr[-2000:]
        digests.append(out.stdout.split()[-1])
    assert digests[0] == digests[1]

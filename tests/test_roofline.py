"""The ER kernel's roofline and profile (``bench/roofline.py``, ``bench/kernel_profile.py``) and
their generated docs block."""

import json

import numpy as np
import pytest

from torobo_sim import docgen
from torobo_sim.bench import roofline
from torobo_sim.errors import UserError
from torobo_sim.pvrnn.model import PVRNN, PVRNNConfig, init_weights


@pytest.mark.parametrize("config", [PVRNNConfig(), PVRNNConfig(d_sizes=(20, 10), z_sizes=(3, 1))])
def test_the_multiply_adds_are_the_weight_matrices_once_per_step_each_way(config):
    # every product of an iteration is one weight matrix times a vector, once per step forward
    # and once transposed backward: the count is the matrices' entries (no bias), 2 T times
    model = init_weights(PVRNN(config), 0)
    entries = sum(p.numel() for p in model.parameters() if p.ndim == 2)
    macs = roofline.er_iteration_macs(config, 100)
    assert macs["forward"] == 100 * entries == macs["backward"]
    assert macs["total"] == 200 * entries
    assert sum(macs["per_step"].values()) == entries


def test_the_probe_measures_a_rate_and_names_the_cpu():
    for dtype in (np.float64, np.float32):
        p = roofline.fma_peak(dtype, repeats=1, iterations=1000, accumulators=(52, 64))
        assert p["peak_gflops"] > 0 and p["accumulators"] in (52, 64)
    e = roofline.efficiency(1_000_000, 1e-3, 10.0)
    assert e["gflops"] == pytest.approx(2.0) and e["fraction_of_peak"] == pytest.approx(0.2)
    cpu = roofline.cpu()
    assert cpu["numba_target"] and isinstance(cpu["simd_flags"], str)


def test_the_profile_covers_every_block_of_an_iteration():
    from torobo_sim.bench.kernel_profile import BLOCKS, profile
    from torobo_sim.pvrnn.fast import FastWindow

    model = init_weights(PVRNN(), 0).double()
    rng = np.random.default_rng(0)
    T = 20
    a, eps, x = rng.normal(0, 0.3, (T, 12)), rng.normal(size=(T, 6)), rng.normal(0, 0.5, (T, 4))
    st = [np.zeros(60), np.zeros(60), np.zeros(30), np.zeros(30)]
    p = profile(FastWindow(model, T), a, eps, x, st, iterations=3, repeats=1)
    assert list(p["blocks"]) == list(BLOCKS)
    assert all(s > 0 for s in p["blocks"].values())
    assert sum(p["blocks"].values()) == pytest.approx(1.0)
    assert p["recurrence"] + p["time_parallel"] + p["adam"] == pytest.approx(1.0)


def test_the_profile_block_needs_the_roofline_fields(tmp_path):
    (tmp_path / "pvrnn.json").write_text(json.dumps({"pvrnn": {"fast_ms": 0.2, "fast_float64_ms": 0.4}}))
    with pytest.raises(UserError, match="pvrnn.json: no 'roofline'"):
        docgen.render("pvrnn-profile", tmp_path)

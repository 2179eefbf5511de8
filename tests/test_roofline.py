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


def test_the_probe_measures_every_vector_width_and_names_the_cpu():
    from torobo_sim.pvrnn.simd import host_vector_bytes

    for dtype in (np.float64, np.float32):
        p = roofline.fma_peak(dtype, repeats=1, iterations=1000, accumulators=(8, 12))
        widths = {"256", "512"} if host_vector_bytes() == 64 else {"256"}
        assert set(p["by_width"]) == widths and str(p["width_bits"]) in widths
        assert p["peak_gflops"] == max(r["fma_gflops"] for r in p["by_width"].values()) > 0
        assert p["accumulators"] in (8, 12)
        assert p["mul_add_gflops"] == max(r["mul_add_gflops"] for r in p["by_width"].values()) > 0
    e = roofline.efficiency(1_000_000, 1e-3, 10.0, 4.0)
    assert e["gflops"] == pytest.approx(2.0) and e["fraction_of_peak"] == pytest.approx(0.2)
    assert e["fraction_of_mul_add_roof"] == pytest.approx(0.5)
    assert "fraction_of_mul_add_roof" not in roofline.efficiency(1_000_000, 1e-3, 10.0)


def test_the_probe_loops_are_fmas_and_separate_multiplies_and_adds():
    # the same chains either way: acc <- acc a + b from 1 + 1e-3 k, summed over the K chains'
    # first lanes; with a = 1 and b = 1e-7 the two agree to rounding, and n steps add n b
    for fused in (True, False):
        k = roofline._probe_kernel(32, 8, fused)
        start = sum(1.0 + 1e-3 * j for j in range(8))
        assert k(1000, 1.0) == pytest.approx(start + 8 * 1000 * 1e-7, rel=1e-12)
    ir = roofline._probe_kernel(32, 8, True).inspect_llvm()
    assert any("llvm.fma.v4f64" in text for text in ir.values())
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


def _kernel_json(before_ms, after_ms, before_x, after_x):
    side = lambda ms, x: {"iteration_ms": ms, "gflops": {p: 1.0 for p in ms},  # noqa: E731
                          "fraction_of_peak": {p: 3.624 / ms[p] / {"float64": 50.0, "float32": 100.0}[p] for p in ms},
                          "episode_x_real_time": x, "episode_ms_per_step": {p: 100.0 / x[p] for p in x},
                          "episode_outside_er_ms_per_step": {p: 3.0 for p in x}}
    b, a = side(before_ms, before_x), side(after_ms, after_x)
    return {"kernel": {"before_revision": "abc1234", "rounds": 5, "episode_steps": 600,
                       "cpu": {"model": "Test CPU", "simd_flags": "avx2 fma", "numba_target": "x86-64", "numba": "0"},
                       "macs_per_iteration": 1_812_000, "peak_gflops": {"float64": 50.0, "float32": 100.0},
                       "before": b, "after": a,
                       "ratio": {"iteration_before_over_after": {p: before_ms[p] / after_ms[p] for p in after_ms},
                                 "episode_after_over_before_float64": {p: after_x[p] / before_x["float64"]
                                                                       for p in after_x}}}}


def test_the_side_by_side_block_applies_the_targets(tmp_path):
    (tmp_path / "kernel.json").write_text(json.dumps(_kernel_json(
        {"float64": 0.40, "float32": 0.20}, {"float64": 0.30, "float32": 0.25},
        {"float64": 5.0, "float32": 8.0}, {"float64": 10.0, "float32": 21.0})))
    text = docgen.render("kernel-side-by-side", tmp_path)
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines() if line.startswith("| ")}
    # 3.624 MFLOP in 0.30 ms against 50 GFLOP/s is 24 %: met; in 0.25 ms against 100 GFLOP/s, 14 %: not met
    assert "0.3 ms (24.2 %)" in rows["ER iteration, float64"] and rows["ER iteration, float64"].endswith("met |")
    assert "not met" not in rows["ER iteration, float64"] and "not met" in rows["ER iteration, float32"]
    assert "1.33x faster" in rows["ER iteration, float64"]
    # the episode against the earlier float64 episode: 10 / 5 = 2x (not met), 21 / 5 = 4.2x (met)
    assert "2.00x the float64 before" in rows["Task 1 episode, float64 (x real time)"]
    assert "not met" in rows["Task 1 episode, float64 (x real time)"]
    assert "4.20x" in rows["Task 1 episode, float32 (x real time)"]
    assert "not met" not in rows["Task 1 episode, float32 (x real time)"]
    assert "`abc1234`" in text and "Test CPU" in text
    assert "(a loop vectorised by LLVM, at its default width)" in text  # a record of the earlier probe
    assert "at most 5 ms per network step" in text  # the earlier float64 step, 100 / 5 = 20 ms, over 4
    assert "Even at the probed peak" not in text  # a kernel.json without its episode's ER: no bound


def test_the_side_by_side_block_bounds_the_episode_by_the_roofline(tmp_path):
    data = _kernel_json({"float64": 0.40, "float32": 0.20}, {"float64": 0.30, "float32": 0.25},
                        {"float64": 5.0, "float32": 8.0}, {"float64": 10.0, "float32": 21.0})
    data["kernel"]["episode_er"] = {"task": "task1", "iterations_per_step": 25, "window": 100,
                                    "macs_per_iteration": 1_000_000}
    (tmp_path / "kernel.json").write_text(json.dumps(data))
    text = docgen.render("kernel-side-by-side", tmp_path)
    # before: 20 ms a step; outside ER 3 ms; ER at peak: 25 x 2 MFLOP at 50 GFLOP/s = 1 ms (float64),
    # at 100 GFLOP/s 0.5 ms (float32): 20 / 4 = 5x and 20 / 3.5 = 5.71x; ER free: 20 / 3 = 6.67x
    assert "at most 5.00x (float64) and 5.71x (float32) the float64 before" in text
    assert "with ER taking no time at all, at most 6.67x (float64) and 6.67x (float32)" in text
    assert "25 iterations on a 100-step window (1,000,000 multiply-adds each)" in text
    assert "The 4x target lies within the at-peak bound." in text  # 4 < 5.71
    assert "multiply-then-add roof" not in text  # a record from before that roof: no such bound
    # the bound at the multiply-then-add roof: 25 x 2 MFLOP at 25 GFLOP/s = 2 ms (float64), at 50
    # GFLOP/s 1 ms (float32): 20 / 5 = 4x and 20 / 4 = 5x
    data["kernel"]["mul_add_roof_gflops"] = {"float64": 25.0, "float32": 50.0}
    data["kernel"]["peak_width_bits"] = {"float64": 256, "float32": 256}
    (tmp_path / "kernel.json").write_text(json.dumps(data))
    text = docgen.render("kernel-side-by-side", tmp_path)
    assert "at the multiply-then-add roof" in text and "at most 4.00x (float64) and 5.00x (float32)" in text
    assert text.rstrip().endswith("the 4x target lies within it in every precision.")
    data["kernel"]["mul_add_roof_gflops"] = {"float64": 20.0, "float32": 50.0}  # float64: 2.5 ms, 20 / 5.5 < 4
    (tmp_path / "kernel.json").write_text(json.dumps(data))
    assert docgen.render("kernel-side-by-side", tmp_path).rstrip().endswith("the 4x target lies within it in float32 only.")
    data["kernel"]["mul_add_roof_gflops"] = {"float64": 2.5, "float32": 5.0}
    data["kernel"]["peak_gflops"] = {"float64": 5.0, "float32": 10.0}  # ER at peak: 10 and 5 ms: 1.54x, 2.5x
    (tmp_path / "kernel.json").write_text(json.dumps(data))
    text = docgen.render("kernel-side-by-side", tmp_path)
    assert "above the at-peak bound in every precision" in text
    assert text.rstrip().endswith("the 4x target lies above that bound in every precision.")


def test_another_machines_side_by_side_block_reads_its_own_record(tmp_path):
    """``kernel-side-by-side-NAME``: the same block from ``machines/NAME/kernel.json``, its link
    to that file; a machine without a record is one line naming the file."""
    (tmp_path / "kernel.json").write_text(json.dumps(_kernel_json(
        {"float64": 0.4}, {"float64": 0.3}, {"float64": 5.0}, {"float64": 10.0})))
    (tmp_path / "machines" / "slow").mkdir(parents=True)
    data = _kernel_json({"float64": 1.2}, {"float64": 0.9}, {"float64": 2.0}, {"float64": 3.0})
    data["kernel"]["cpu"]["model"] = "Slow CPU"
    # a record of the probe that knows its vector widths and measures the multiply-then-add roof
    data["kernel"]["peak_width_bits"] = {"float64": 512, "float32": 512}
    data["kernel"]["mul_add_roof_gflops"] = {"float64": 25.0, "float32": 50.0}
    (tmp_path / "machines" / "slow" / "kernel.json").write_text(json.dumps(data))
    here, there = docgen.render("kernel-side-by-side", tmp_path), docgen.render("kernel-side-by-side-slow", tmp_path)
    assert "Test CPU" in here and "Slow CPU" not in here
    assert ("float32 100.0 GFLOP/s (512-bit vectors); multiply-then-add roof float64 25.0 GFLOP/s, "
            "float32 50.0 GFLOP/s;") in there
    assert "Slow CPU" in there and "0.9 ms" in there and "1.50x the float64 before" in there
    assert f"[`docs/{tmp_path.name}/machines/slow/kernel.json`]({tmp_path.name}/machines/slow/kernel.json)" in there
    with pytest.raises(UserError, match=r"machines/none/kernel\.json: no such"):
        docgen.render("kernel-side-by-side-none", tmp_path)


def test_a_precision_the_earlier_tree_lacks_is_against_float64_of_this_tree(tmp_path):
    """float64-fastexp has no before (the earlier tree has no such setting): its iteration is
    compared with this tree's float64, against the float64 peak (``peak_dtype``)."""
    data = _kernel_json({"float64": 0.40, "float32": 0.20}, {"float64": 0.30, "float32": 0.25},
                        {"float64": 5.0, "float32": 8.0}, {"float64": 10.0, "float32": 21.0})
    k = data["kernel"]
    k["peak_dtype"] = {"float64": "float64", "float32": "float32", "float64-fastexp": "float64"}
    a = k["after"]
    a["iteration_ms"]["float64-fastexp"] = 0.24
    a["fraction_of_peak"]["float64-fastexp"] = 3.624 / 0.24 / 50.0
    a["episode_x_real_time"]["float64-fastexp"] = 12.0
    a["episode_ms_per_step"]["float64-fastexp"] = 100.0 / 12.0
    a["episode_outside_er_ms_per_step"]["float64-fastexp"] = 3.0
    k["ratio"]["episode_after_over_before_float64"]["float64-fastexp"] = 12.0 / 5.0
    k["ratio"]["iteration_float64_over"] = {p: 0.30 / ms for p, ms in a["iteration_ms"].items()}
    (tmp_path / "kernel.json").write_text(json.dumps(data))
    text = docgen.render("kernel-side-by-side", tmp_path)
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ") for line in text.splitlines() if line.startswith("| ")}
    row = rows["ER iteration, float64-fastexp"]
    assert row[1] == "-" and row[2] == "0.24 ms (30.2 %)" and row[3] == "1.25x faster than float64 after"
    assert rows["Task 1 episode, float64-fastexp (x real time)"][1:4] == ["-", "12.0", "2.40x the float64 before"]


def test_a_revision_that_git_does_not_know_is_one_line(tmp_path):
    from torobo_sim.bench.kernel import export

    with pytest.raises(UserError, match="cannot export revision no-such-revision"):
        export("no-such-revision", tmp_path)


def test_the_worker_refuses_a_tree_it_did_not_import(tmp_path):
    import subprocess
    import sys

    from torobo_sim.bench.kernel import WORKER

    r = subprocess.run([sys.executable, str(WORKER), str(tmp_path)], input='{"iteration": "float64"}\n',
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not from" in r.stderr and r.stdout == ""  # no answer to any request


def test_a_slower_setting_is_said_to_be_slower():
    assert docgen._faster(1.25) == "1.25x faster" and docgen._faster(0.8) == "1.25x slower"


def test_the_worker_answers_requests_until_its_input_ends():
    """``bench kernel``'s worker stays up: its precisions first, then one answer per request."""
    from torobo_sim.bench.kernel import _Worker
    from torobo_sim.paths import ROOT

    w = _Worker(ROOT)
    try:
        assert w.precisions[:2] == ["float64", "float32"]
        first, second = w.ask(iteration="float64"), w.ask(iteration="float64")  # one precision: one compile at most
        assert first["ms"] > 0 and second["ms"] > 0
    finally:
        w.close()
    assert w.proc.returncode == 0

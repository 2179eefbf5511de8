"""The docs stand on their own: generated tables match their sources, the README is short and
keeps the quick start, local links resolve, and nothing points outside the repository."""

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from torobo_sim import docgen

ROOT = Path(__file__).resolve().parents[1]


def test_generated_tables_are_up_to_date():
    assert docgen.stale() == [], "run: torobo-sim docs"


def test_a_stale_table_is_caught(tmp_path):
    bench = tmp_path / "benchmarks"
    bench.mkdir()
    (bench / "loop.json").write_text(json.dumps({"loop": {"steps": 3000, "x_real_time": 7.5}}))
    page = tmp_path / "page.md"
    page.write_text("x\n<!-- generated: bench-loop -->\nold\n<!-- end generated: bench-loop -->\n"
                    "<!-- generated: commands -->\n<!-- end generated: commands -->\n")
    assert docgen.stale([page], bench) == [str(page)]
    page.write_text(docgen.regenerate(page.read_text(), bench_dir=bench))
    assert docgen.stale([page], bench) == []
    assert "| `x_real_time` | 7.5 |" in page.read_text() and "`torobo-sim run`" in page.read_text()
    (bench / "loop.json").write_text(json.dumps({"loop": {"steps": 3000, "x_real_time": 6.1}}))
    assert docgen.stale([page], bench) == [str(page)]  # the file moved on, the table did not


def test_a_missing_benchmark_file_is_one_line(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("<!-- generated: bench-nope -->\n<!-- end generated: bench-nope -->\n")
    with pytest.raises(docgen.UserError, match=r"nope\.json: no such benchmark file"):
        docgen.stale([page], tmp_path)


def test_kernel_table_sets_before_beside_after(tmp_path):
    bench = tmp_path / "benchmarks"
    for sub in (docgen.BEFORE_KERNEL, docgen.AFTER_KERNEL):
        (bench / sub).mkdir(parents=True)
    for d, fast, x in ((bench / docgen.BEFORE_KERNEL, {"fast_ms": 0.4}, 6.0),
                       (bench / docgen.AFTER_KERNEL, {"fast_ms": 0.2, "fast_float64_ms": 0.3}, 8.0)):
        (d / "pvrnn.json").write_text(json.dumps({"pvrnn": fast}))
        (d / "loop.json").write_text(json.dumps({"loop": {"x_real_time": x}}))
    rows = {line.split(" | ")[0].lstrip("| "): line for line in docgen.kernel_table(bench).splitlines()}
    assert rows["ER iteration, float64 (ms)"].endswith("| 0.4 | 0.3 | 0.75 | - |")
    assert rows["ER iteration, float32 (ms)"].endswith("| - | 0.2 | - | <= 0.21: met |")
    assert rows["one Task 1 episode, float64 (x real time)"].endswith("| 6 | 8 | 1.33 | - |")
    assert rows["one Task 1 episode, float32 (x real time)"].endswith("| - | - | - | >= 15: - |")
    assert rows["training epoch, full BPTT (s)"].endswith("| - | - | - | <= 0.23: - |")


def _pvrnn_record(model, target, f64_ms, frac64, f32_ms, frac32, width=None):
    """A bench pvrnn record; with ``width`` one whose probe knew its vector width and measured the
    multiply-then-add roof (at half the peak), else one from the earlier, vectorised-loop probe."""
    def entry(peak, frac):
        e = {"gflops": 1.0, "peak_gflops": peak, "fraction_of_peak": frac}
        if width:
            e.update(probe_width_bits=width, mul_add_roof_gflops=peak / 2, fraction_of_mul_add_roof=2 * frac)
        return e
    roof = {"cpu": {"model": model, "numba_target": target, "simd_flags": "avx2", "numba": "0"},
            "macs_per_iteration": 1, "float64": entry(2.0, frac64), "float32": entry(4.0, frac32)}
    return json.dumps({"pvrnn": {"fast_float64_ms": f64_ms, "fast_ms": f32_ms, "roofline": roof}})


def test_the_machines_table_has_a_row_per_machine_and_precision(tmp_path):
    bench = tmp_path / "benchmarks"
    (bench / "machines" / "slow").mkdir(parents=True)
    (bench / "pvrnn.json").write_text(_pvrnn_record("Fast CPU", "znver3", 0.3, 0.25, 0.15, 0.2))
    (bench / "machines" / "slow" / "pvrnn.json").write_text(
        _pvrnn_record("Slow CPU", "skylake-avx512", 0.9, 0.12, 0.6, 0.1, width=512))
    rows = [line for line in docgen.pvrnn_machines(bench).splitlines()[2:]]
    assert len(rows) == 4
    assert rows[0].startswith("| Fast CPU (`znver3`), [`benchmarks/pvrnn.json`]")
    # the earlier probe: a vectorised loop's peak, no multiply-then-add roof
    assert rows[0].endswith("| float64 | 0.3 | 1 | 2 (vectorised loop) | 25.0 % | - | - | met |")
    assert rows[1].endswith("| float32 | 0.15 | 1 | 4 (vectorised loop) | 20.0 % | - | - | met |")
    assert "machines/slow/pvrnn.json" in rows[3]
    assert rows[3].endswith("| float32 | 0.6 | 1 | 4 (512-bit) | 10.0 % | 2 | 20.0 % | not met |")
    (bench / "machines" / "slow" / "pvrnn.json").write_text(json.dumps({"pvrnn": {"fast_ms": 1, "fast_float64_ms": 1}}))
    with pytest.raises(docgen.UserError, match=r"slow/pvrnn\.json: no 'roofline'"):
        docgen.pvrnn_machines(bench)


def test_the_storage_table_lists_the_records_with_the_choice_and_names_the_others(tmp_path):
    bench = tmp_path / "benchmarks"
    for name in ("a", "b"):
        (bench / "machines" / name).mkdir(parents=True)
    (bench / "pvrnn.json").write_text(_pvrnn_record("Old CPU", "znver3", 0.3, 0.25, 0.15, 0.2))
    for name, chosen, probe, whole in (("a", "float64", 0.7, 0.9), ("b", "float32", 1.2, 0.98)):
        rec = json.loads(_pvrnn_record(f"CPU {name}", "rocketlake", 0.2, 0.15, 0.1, 0.14, width=512))
        rec["pvrnn"]["storage"] = {"chosen": chosen, "probe_float64_over_float32": probe,
                                   "iteration_float64_over_float32": whole, "chosen_is_faster": name == "a"}
        (bench / "machines" / name / "pvrnn.json").write_text(json.dumps(rec))
    lines = docgen.pvrnn_storage(bench).splitlines()
    rows = [line for line in lines if line.startswith("| CPU")]
    assert rows[0].endswith("machines/a/pvrnn.json) | float64 | 0.70 | 0.90 | yes |")
    assert rows[1].endswith("machines/b/pvrnn.json) | float32 | 1.20 | 0.98 | no |")
    assert lines[-1] == ("Made before `FastWindow` chose (float32 storage throughout): "
                         "[`benchmarks/pvrnn.json`](benchmarks/pvrnn.json).")


def _card(name, data, bar_applies=True, passes=True):
    return {"name": name, "data": data, "epochs": 10, "wall_time_s": 12.4,
            "final_loss_terms": {"loss": 0.5, "recon": 0.25, "kl1": 0.125, "kl2": 0.0625},
            "quality": {"period": 20, "primitive_counts": {"A": 1, "B": 2, "C": 3, "D": 4}, "fit_fraction": 0.9,
                        "mean_tv": 0.1, "forbidden_fraction": 0.05, "passes": passes, "bar_applies": bar_applies}}


def test_model_table_is_read_from_the_cards(tmp_path):
    (tmp_path / "a_seed0.json").write_text(json.dumps(_card("a_seed0", "pfsm", passes=False)))
    (tmp_path / "b_seed0.json").write_text(json.dumps(_card("b_seed0", "task3", bar_applies=False)))
    pfsm = docgen.model_cards_table("pfsm", tmp_path).splitlines()
    assert pfsm[-1] == "| a_seed0 | 10 | 12 | 0.5000 | 0.2500 | 0.125 | 0.062 | 20 | 1/2/3/4 | 0.90 | 0.100 | 0.050 | no |"
    task3 = docgen.model_cards_table("task3", tmp_path).splitlines()
    assert task3[-1] == "| b_seed0 | 10 | 12 | 0.5000 | 0.2500 | 0.125 | 0.062 | 20 | 1/2/3/4 |"  # no bar: no pass columns
    with pytest.raises(docgen.UserError, match="no model card with data 'nope'"):
        docgen.model_cards_table("nope", tmp_path)
    (tmp_path / "b_seed1.json").write_text(json.dumps({**_card("b_seed1", "task3"), "final_loss_terms": {}}))
    with pytest.raises(docgen.UserError, match=r"b_seed1\.json: a model card without field 'loss'"):
        docgen.model_cards_table("task3", tmp_path)
    (tmp_path / "c.json").write_text("{")
    with pytest.raises(docgen.UserError, match=r"c\.json: not JSON"):
        docgen.model_cards_table("pfsm", tmp_path)


def test_weights_norm_is_read_from_the_checkpoints(tmp_path):
    import torch

    from torobo_sim.pvrnn.checkpoint import save_checkpoint
    from torobo_sim.pvrnn.model import PVRNN

    model = PVRNN()
    with torch.no_grad():
        for p in model.parameters():
            p.fill_(0.0)
        next(model.parameters()).view(-1)[:2] = torch.tensor([3.0, 4.0])   # ||theta_0|| = 5
    save_checkpoint(tmp_path / "a_seed0.pt", model, {"seed": 0})
    (tmp_path / "a_seed0.json").write_text(json.dumps(_card("a_seed0", "pfsm")))
    n = sum(v.numel() for v in model.state_dict().values())
    assert docgen.weights_norm_table("pfsm", tmp_path).splitlines()[-1] == f"| a_seed0 | {n} | 5.0 |"
    with pytest.raises(docgen.UserError, match="no model card with data 'task3'"):
        docgen.weights_norm_table("task3", tmp_path)
    (tmp_path / "b_seed0.json").write_text(json.dumps(_card("b_seed0", "pfsm")))   # a card without its checkpoint
    with pytest.raises(docgen.UserError, match=r"b_seed0\.pt: checkpoint not found"):
        docgen.weights_norm_table("pfsm", tmp_path)


def test_calibration_tables_are_read_from_the_records(tmp_path):
    human = {"accepted": True, "human": {"integral_gain": 200.0},
             "tried": [{"integral_gain": 0.0, "share_mean": 0.4, "share_per_run": [0.41, 0.39], "max_force_per_run": [99.6, 80.0]},
                       {"integral_gain": 200.0, "share_mean": 0.56, "share_per_run": [0.55, 0.57], "max_force_per_run": [140.0, 130.0]}]}
    (tmp_path / "taskx_human.json").write_text(json.dumps(human))
    rows = docgen.calibration_human_table(tmp_path).splitlines()
    assert "accepted K_I = 200" in rows[0]
    assert rows[-2:] == ["| 0 | 0.400 | 0.410, 0.390 | 100 N |", "| **200** | **0.560** | 0.550, 0.570 | 140 N |"]
    run = {"median_dwell_high": 86.5, "median_dwell_low": 107.0, "n_high_to_low": 5, "bounce_fraction": 0.0, "passes": True}
    reg = {"accepted": True, "regulation": {"thr_high": 0.151, "thr_low": 0.00462, "temp": 0.0016, "er_signal": "online"},
           "tried": [{"stage": 0, "q_high": 0.5, "q_low": 0.25, "passes": False, "runs": [run]},
                     {"stage": 1, "q_high": 0.5, "q_low": 0.25, "passes": True, "runs": [run, run]}]}
    (tmp_path / "taskx_regulation.json").write_text(json.dumps(reg))
    assert docgen.calibration_regulation_table(tmp_path).splitlines()[-1] == (
        "| taskx | stage 1 (online E_r), candidate (0.5, 0.25) | 0.151 | 0.00462 | 0.0016 | online | 86.5/107/5/0, 86.5/107/5/0 |")
    (tmp_path / "taskx_regulation.json").write_text(json.dumps({**reg, "regulation": {}}))
    with pytest.raises(docgen.UserError, match=r"taskx_regulation\.json: not a regulation calibration record"):
        docgen.calibration_regulation_table(tmp_path)
    (tmp_path / "taskx_human.json").write_text("[")
    with pytest.raises(docgen.UserError, match=r"taskx_human\.json: not JSON"):
        docgen.calibration_human_table(tmp_path)


def test_baseline_table_marks_what_caught_each_planted_change(tmp_path):
    rec = {"run": {"task": "t", "model": "m.pt", "policy": "adaptive", "seed": 0, "steps": 10},
           "metrics": {"a": 10.0, "b": 2.0}, "tolerances": {"a": {"rel": 0.1, "abs": 0.5}, "b": {"rel": 0.0, "abs": 1}},
           "planted": {"x2": {"metrics": {"a": 20.0, "b": 2.5}, "caught_by": ["a: 20 vs baseline 10"]}}}
    (tmp_path / "baseline.json").write_text(json.dumps(rec))
    rows = docgen.baseline_planted_table(tmp_path / "baseline.json").splitlines()
    assert rows[-2:] == ["| `a` | 10.0 | 1.5 | **20.0** (caught) |", "| `b` | 2 | 1 | 2.5 |"]
    (tmp_path / "baseline.json").write_text(json.dumps({**rec, "planted": {"x2": {"metrics": {}}}}))
    with pytest.raises(docgen.UserError, match=r"baseline\.json: not a regression baseline"):
        docgen.baseline_planted_table(tmp_path / "baseline.json")


def test_every_benchmark_table_has_its_file():
    for path in docgen.doc_files():
        for m in docgen.BLOCK.finditer(path.read_text()):
            if m.group("name").startswith("bench-"):  # bench-SUITE or bench-SUITE-MACHINE
                suite, where = docgen.bench_block(m.group("name"))
                assert (where / f"{suite}.json").is_file(), m.group("name")


def test_readme_is_short_and_keeps_the_quick_start():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 250
    assert "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/torobo-sim demo" in text
    test_cmd = "python3 -m venv .venv && .venv/bin/pip install -e '.[test]' && .venv/bin/python -m pytest -q"
    assert test_cmd in text
    ci = (ROOT / ".ci" / "run").read_text()
    assert "python3 -m venv .venv && .venv/bin/pip install -q -e '.[test]' && .venv/bin/python -m pytest -q" in ci


def _dangling_links(pages) -> list[str]:
    """'page -> target' for each local link of ``pages`` whose target does not exist."""
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    return [f"{page} -> {target}" for page in pages for target in link.findall(page.read_text())
            if "://" not in target and not (page.parent / target).resolve().exists()]


def test_local_links_resolve(tmp_path):
    assert _dangling_links(docgen.doc_files()) == []  # every page's links, no page exempt
    (tmp_path / "there.md").write_text("x")
    page = tmp_path / "page.md"
    page.write_text("[a](there.md#top) [b](nowhere.md) [c](https://example.org/x.md)")
    assert _dangling_links([page]) == [f"{page} -> nowhere.md"]


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="not a git checkout")
def test_nothing_points_outside_the_repository():
    patterns = ["shared" + "/", "method.md" + " section", "the " + "issue", "torobo_facts" + ".yaml"]
    args = ["git", "grep", "-n", "-I"] + [a for p in patterns for a in ("-e", p)]
    out = subprocess.run(args, cwd=ROOT, capture_output=True, text=True)
    assert out.stdout == ""


def test_a_benchmark_of_another_machine_is_its_own_block(tmp_path):
    """``bench-SUITE-MACHINE``: every figure of ``machines/MACHINE/SUITE.json``, linked; a machine
    without that record is one line naming the file."""
    bench = tmp_path / "benchmarks"
    (bench / "machines" / "slow").mkdir(parents=True)
    (bench / "interact.json").write_text(json.dumps({"interact": {"float64": {"achieved_hz": 10.0}}}))
    (bench / "machines" / "slow" / "interact.json").write_text(json.dumps({"interact": {"float64": {"achieved_hz": 9.5}}}))
    here = docgen.render("bench-interact", bench)
    there = docgen.render("bench-interact-slow", bench)
    assert here.startswith("From [`docs/benchmarks/interact.json`](benchmarks/interact.json):")
    assert there.startswith("From [`docs/benchmarks/machines/slow/interact.json`](benchmarks/machines/slow/interact.json):")
    assert "| `float64.achieved_hz` | 9.5 |" in there and "| `float64.achieved_hz` | 10.0 |" in here
    with pytest.raises(docgen.UserError, match=r"machines/none/interact\.json"):
        docgen.render("bench-interact-none", bench)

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


def test_every_benchmark_table_has_its_file():
    for path in docgen.doc_files():
        for m in docgen.BLOCK.finditer(path.read_text()):
            if m.group("name").startswith("bench-"):
                assert (docgen.BENCH_DIR / f"{m.group('name')[6:]}.json").is_file()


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

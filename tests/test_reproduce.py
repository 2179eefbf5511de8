"""reproduce: REPRODUCTION.md from a full (synthetic, short) experiment set holds the
signature table per task, the policy comparison, the figures, and says what did not appear."""

import json

import pytest

from torobo_sim.analysis import synthetic
from torobo_sim.cli import main
from conftest import STUDY  # the shipped task files, by name


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("exp") / "runs"
    synthetic.write_experiment(d, tasks=(STUDY["task1"], STUDY["task2"]), steps=600)
    synthetic.write_experiment(d, tasks=(STUDY["task3"],), steps=300, effect=0.0)  # Task 3: no regime effect at all
    return d


def test_reproduction_document(runs, tmp_path):
    out = tmp_path / "analysis"
    out.mkdir()
    assert main(["reproduce", str(runs), "--out", str(out)]) == 0
    doc = (out / "REPRODUCTION.md").read_text()
    res = json.loads((out / "reproduction_metrics.json").read_text())
    assert len(res["inputs"]) == 36 and all(len(i["sha256"]) == 64 for i in res["inputs"])
    assert "## What came out" in doc
    for task in ("task1", "task2", "task3"):
        section = doc.split(f"## {task}\n")[1].split("\n## ")[0]
        assert "### Signature" in section and "### Adaptive against fixed-high and fixed-low" in section
        for phrase in ("lower reconstruction error", "higher KL in layer 1", "higher KL in layer 2",
                       "lower prospective prediction error", "lower excess torque"):
            assert phrase in section
        for kind in ("timeseries", "regimes", "policies"):
            assert f"figures/{task}_{kind}.png" in section and (out / "figures" / f"{task}_{kind}.png").is_file()
    assert (out / "figures" / "kpca_task1_task2.png").is_file() and (out / "figures" / "kpca_task3.png").is_file()
    # the absent Task 3 effect is reported as absent, not hidden
    t3 = doc.split("## task3\n")[1]
    assert "| lower excess torque (`excess_torque`)" in t3
    assert "no (CI includes 0)" in t3 or "no: opposite" in t3
    summary = doc.split("## What came out")[1].split("\n## ")[0]
    assert "**task3**" in summary and "not shown" in summary
    assert main(["reproduce", str(runs), "--out", str(out)]) == 2  # no overwrite without --force


def test_incomplete_set_is_refused_or_stated(runs, tmp_path, capsys):
    part = tmp_path / "part"
    part.mkdir()
    for p in sorted(runs.glob("task1_*.mcap")):
        (part / p.name).write_bytes(p.read_bytes())
    assert main(["reproduce", str(part), "--out", str(tmp_path / "a")]) == 2
    assert "incomplete experiment set" in capsys.readouterr().err
    assert main(["reproduce", str(part), "--out", str(tmp_path / "a"), "--allow-incomplete"]) == 0
    doc = (tmp_path / "a" / "REPRODUCTION.md").read_text()
    assert "incomplete" in doc and "task2/adaptive: 0 of 4 models" in doc

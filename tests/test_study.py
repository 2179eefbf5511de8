"""Studies as specs (runner.study): the shipped studies are valid sweep specs, a study runs on
the sweep engine and resumes, its block records its inputs, and `docs --check` lists a block
whose task file, model or numerics changed since its study ran (analysis.blocks)."""

import hashlib
import os
import shutil
from pathlib import Path

import pytest

from torobo_sim import docgen, paths
from torobo_sim.analysis import blocks
from torobo_sim.cli import main
from torobo_sim.errors import UserError
from torobo_sim.numerics import NUMERICS_VERSION
from torobo_sim.runner import study as study_mod
from torobo_sim.runner.sweep_spec import check_spec, read_spec

SHIPPED = ("full", "sensor_faults", "graded", "task1_sensitivity", "float32", "learned_fronts", "precision_faults",
           "adaptation", "operators")  # valid specs; their blocks need not be generated yet
MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"


def _sha(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def test_study_help_lists_the_studies(capsys):
    with pytest.raises(SystemExit) as e:
        main(["study", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for name in SHIPPED:
        assert f"  {name}: " in out, name


def test_every_shipped_study_is_a_sweep_spec_with_its_target(monkeypatch):
    monkeypatch.chdir(paths.ROOT)  # a plain sweep spec's paths are taken from the current folder
    assert set(SHIPPED) <= set(study_mod.study_names())
    for name in SHIPPED:
        s = study_mod.load_study(name)
        study_mod.check_study(s)  # every condition's spec, as torobo-sim sweep checks it
        check_spec(read_spec(s.path), str(s.path))  # the file itself is a sweep spec ([study] aside)
        assert (paths.ROOT / s.table["doc"]).parent.is_dir()


def _tiny(folder: Path, doc: Path, **extra) -> Path:
    lines = ['tasks = ["task1"]', f'models = ["{MODEL}"]', 'policies = ["adaptive"]', "seeds = [0, 1]", "steps = 30",
             "", "[study]", 'description = "a tiny study"', 'compute = "analyze"', 'table = "sensor_faults"',
             f'doc = "{doc}"', 'block = "tiny"'] + [f"{k} = {v}" for k, v in extra.items()]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "tiny.toml").write_text("\n".join(lines) + "\n")
    return folder


def test_a_study_checks_its_block_before_any_run(tmp_path):
    doc = tmp_path / "page.md"
    doc.write_text("no markers here\n")
    studies = _tiny(tmp_path / "studies", doc)
    with pytest.raises(UserError, match="no generated block 'tiny'"):
        study_mod.run_study("tiny", out=tmp_path / "out", folder=studies, progress=False)
    assert not (tmp_path / "out").exists()


def test_a_stopped_condition_stops_the_study(tmp_path, monkeypatch):
    """SIGINT or SIGTERM ends the sweep of the condition running; no later condition starts,
    and nothing is written (run the study again: it resumes)."""
    from types import SimpleNamespace

    import torobo_sim.runner.sweep as sweep

    doc = tmp_path / "page.md"
    doc.write_text("<!-- generated: tiny -->\n<!-- end generated: tiny -->\n")
    folder = _tiny(tmp_path / "studies", doc)
    with open(folder / "tiny.toml", "a") as f:
        f.write('[study.conditions.a]\n[study.conditions.b]\nset = {"sensor.noise_std" = 0.02}\n')
    started = []

    def stopped_sweep(spec, out_dir, **_kw):
        started.append(Path(out_dir).name)
        run = SimpleNamespace(label="task1 pfsm_seed0 adaptive s0")
        return SimpleNamespace(runs=[run]), [SimpleNamespace(run=run, status="interrupted")]

    monkeypatch.setattr(sweep, "run_sweep", stopped_sweep)
    with pytest.raises(UserError, match=r"study tiny: 1 run\(s\) not done, e.g. task1 pfsm_seed0 adaptive s0 \(interrupted\)"):
        study_mod.run_study("tiny", out=tmp_path / "out", folder=folder, progress=False)
    assert started == ["a"] and doc.read_text().count("\n") == 2


def test_a_tiny_study_writes_its_block_and_resumes(tmp_path, monkeypatch):
    doc = tmp_path / "page.md"
    doc.write_text("before\n<!-- generated: tiny -->\n<!-- end generated: tiny -->\nafter\n")
    studies = _tiny(tmp_path / "studies", doc)
    out = tmp_path / "out"
    res = study_mod.run_study("tiny", out=out, folder=studies, max_parallel=2, progress=False)
    assert res["runs"] == 2 and res["ran"] == 2
    text = doc.read_text()
    assert text.startswith("before\n") and text.endswith("after\n")
    (path, name, info), = blocks.study_blocks([doc])
    logs = sorted(out.glob("*.mcap"))
    assert name == "tiny" and info["study"] == "tiny" and info["spec_sha256"] == _sha(studies / "tiny.toml")
    assert info["numerics_version"] == NUMERICS_VERSION
    assert info["tasks"] == {"task1.toml": _sha(paths.tasks_dir() / "task1.toml")}
    assert info["models"] == {"models/pfsm_seed0.pt": _sha(MODEL)}
    assert info["logs"] == {p.name: _sha(p) for p in logs} and len(logs) == 2
    assert "| all runs |" in text and "| 2 |" in text  # the table, from the two logs
    assert docgen.regenerate(text) == text  # `torobo-sim docs` leaves a study's block alone

    logs[1].unlink()  # an interrupted study: one log missing
    again = study_mod.run_study("tiny", out=out, folder=studies, max_parallel=2, progress=False)
    assert again["runs"] == 2 and again["ran"] == 1  # only the missing run ran
    assert logs[0].is_file() and logs[1].is_file()
    assert blocks.stale_blocks([doc]) == []


def test_the_full_studys_output_is_reproduction_md_as_one_block(tmp_path):
    """compute = "reproduce": the whole REPRODUCTION.md is the study's block (synthetic logs
    stand in for the sweep's, through the same plans)."""
    from types import SimpleNamespace

    from torobo_sim.analysis import synthetic
    from conftest import STUDY

    logs = synthetic.write_experiment(tmp_path / "out", tasks=(STUDY["task1"],), steps=300)
    (tmp_path / "analysis").mkdir()
    doc = tmp_path / "analysis" / "REPRODUCTION.md"
    (tmp_path / "studies").mkdir()
    (tmp_path / "studies" / "full.toml").write_text(
        'tasks = ["task1"]\nmodels = "models/pfsm_seed*.pt"\npolicies = ["adaptive"]\nseeds = [0]\n'
        f'[study]\ncompute = "reproduce"\ndoc = "{doc}"\nblock = "reproduction"\n')
    s = study_mod.load_study("full", tmp_path / "studies")
    runs = [SimpleNamespace(task="task1", task_file=paths.TASKS_DIR / "task1.toml", model=MODEL, policy="adaptive",
                            out=p) for p in logs]
    written, _figure = study_mod.compute_and_write(s, tmp_path / "out", [("", SimpleNamespace(runs=runs))])
    assert written == [f"{doc}#reproduction"]
    text = doc.read_text()
    assert text.startswith("<!-- generated: reproduction -->\n<!-- study: {")
    assert text.rstrip().endswith("<!-- end generated: reproduction -->") and "# Reproduction of the study's signature" in text
    (_p, _n, info), = blocks.study_blocks([doc])
    assert info["logs"] == {p.name: _sha(p) for p in logs} and blocks.stale_blocks([doc]) == []


def test_the_full_study_keeps_other_studies_blocks_and_writes_its_summaries(tmp_path):
    """Another study's block in REPRODUCTION.md survives the full study's rewrite (as an empty
    place before that study ran, then as that study wrote it), and the summary blocks (README's
    "What came out") get the effects table."""
    from types import SimpleNamespace

    from torobo_sim.analysis import synthetic
    from conftest import STUDY

    logs = synthetic.write_experiment(tmp_path / "out", tasks=(STUDY["task1"],), steps=300)
    (tmp_path / "analysis").mkdir()
    doc = tmp_path / "analysis" / "REPRODUCTION.md"
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n## What came out\n\n<!-- generated: what-came-out -->\n"
                      "<!-- end generated: what-came-out -->\n")
    studies = tmp_path / "studies"
    studies.mkdir()
    (studies / "full.toml").write_text(
        'tasks = ["task1"]\nmodels = "models/pfsm_seed*.pt"\npolicies = ["adaptive"]\nseeds = [0]\n'
        f'[study]\ncompute = "reproduce"\ndoc = "{doc}"\nblock = "reproduction"\n'
        f'summary = [{{doc = "{readme}", block = "what-came-out"}}]\n')
    (studies / "other.toml").write_text(
        'tasks = ["task1"]\nmodels = "models/pfsm_seed0.pt"\npolicies = ["adaptive"]\nseeds = [0]\n'
        f'[study]\ncompute = "analyze"\ntable = "graded"\ndoc = "{doc}"\nblock = "other-block"\n')
    s = study_mod.load_study("full", studies)
    runs = [SimpleNamespace(task="task1", task_file=paths.TASKS_DIR / "task1.toml", model=MODEL, policy="adaptive",
                            out=p) for p in logs]
    plans = [("", SimpleNamespace(runs=runs))]
    written, _figure = study_mod.compute_and_write(s, tmp_path / "out", plans)
    assert written == [f"{doc}#reproduction", f"{readme}#what-came-out"]
    text = doc.read_text()
    assert "<!-- generated: other-block -->\n<!-- end generated: other-block -->" in text
    assert text.index("<!-- end generated: reproduction -->") < text.index("<!-- generated: other-block -->")
    guest = blocks.study_block("other-block", {k: "x" for k in blocks.HEADER_KEYS}, "a guest's table\n")
    doc.write_text(text.replace("<!-- generated: other-block -->\n<!-- end generated: other-block -->", guest))
    study_mod.compute_and_write(s, tmp_path / "out", plans)
    assert guest in doc.read_text()
    (_p, name, info), = blocks.study_blocks([readme])
    body = readme.read_text()
    assert name == "what-came-out" and info["study"] == "full"
    assert "| lower excess torque |" in body and "adaptive between the fixed policies?" in body


def test_a_summary_must_be_a_list_of_doc_and_block(tmp_path):
    (tmp_path / "s.toml").write_text('tasks = ["task1"]\nmodels = "m.pt"\npolicies = ["adaptive"]\nseeds = [0]\n'
                                     '[study]\ncompute = "reproduce"\ndoc = "x.md"\nblock = "b"\n'
                                     'summary = {doc = "README.md"}\n')
    with pytest.raises(UserError, match=r"s.toml: \[study\] summary: expected a list"):
        study_mod.load_study("s", tmp_path)


def _page_with_blocks(tmp_path) -> Path:
    """Two study blocks recording the shipped task1 and task3 files and their models."""
    page = tmp_path / "page.md"
    parts = []
    for task, model in (("task1", "pfsm_seed0"), ("task3", "task3_seed0")):
        info = {"study": f"s_{task}", "spec_sha256": "0" * 64, "numerics_version": NUMERICS_VERSION,
                "tasks": {f"{task}.toml": _sha(paths.TASKS_DIR / f"{task}.toml")},
                "models": blocks.file_hashes([paths.MODELS_DIR / f"{model}.pt"]), "policies": {}, "logs": {}}
        parts.append(blocks.study_block(f"b-{task}", info, "| a | table |\n"))
    page.write_text("# page\n\n" + "\n\n".join(parts) + "\n")
    return page


def test_a_changed_regulation_value_in_a_copied_task_folder_marks_its_blocks_stale(tmp_path, monkeypatch):
    page = _page_with_blocks(tmp_path)
    tasks = tmp_path / "tasks"
    shutil.copytree(paths.TASKS_DIR, tasks)
    monkeypatch.setenv("TOROBO_SIM_TASKS", str(tasks))
    assert blocks.stale_blocks([page]) == [] and docgen.stale_study_blocks([page]) == []
    text = (tasks / "task1.toml").read_text()
    assert "thr_high = 0.151\n" in text
    (tasks / "task1.toml").write_text(text.replace("thr_high = 0.151\n", "thr_high = 0.152\n"))
    stale = docgen.stale_study_blocks([page])
    assert stale == [f"{page}: block b-task1 (study s_task1): task file {tasks / 'task1.toml'} changed"]


def test_another_numerics_version_or_model_marks_blocks_stale(tmp_path):
    page = _page_with_blocks(tmp_path)
    stale = blocks.stale_blocks([page], numerics_version=NUMERICS_VERSION + 1)
    assert len(stale) == 2 and all(f"numerics version {NUMERICS_VERSION} (the code has" in s for s in stale)
    root = tmp_path / "root"
    (root / "models").mkdir(parents=True)
    (root / "models" / "pfsm_seed0.pt").write_bytes(b"another model")
    (root / "models" / "task3_seed0.pt").write_bytes((paths.MODELS_DIR / "task3_seed0.pt").read_bytes())
    assert blocks.stale_blocks([page], root=root) == [
        f"{page}: block b-task1 (study s_task1): model models/pfsm_seed0.pt changed"]


def test_a_studys_empty_block_is_kept_and_listed_as_not_generated(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("x\n<!-- generated: sensor-faults -->\n<!-- end generated: sensor-faults -->\n")
    assert docgen.regenerate(page.read_text()) == page.read_text()
    assert docgen.pending_study_blocks([page]) == [
        f"{page}: block sensor-faults (study sensor_faults): not generated yet"]


def test_no_study_block_of_the_docs_is_stale():
    assert docgen.stale_study_blocks() == [], "rerun the studies listed (torobo-sim study NAME)"


def test_conditions_analysed_side_by_side_give_what_each_gives_alone(tmp_path):
    """``analyze_conditions`` in two worker processes: each condition's result (and its
    metrics.json) is the one of the same analysis run here, in the jobs' order; a worker's
    error reaches the caller as the user's one-line error."""
    import json

    from torobo_sim.analysis import synthetic
    from conftest import STUDY

    jobs = []
    for k, name in enumerate(("a", "b")):
        logs = synthetic.write_experiment(tmp_path / name, models=2, tasks=(STUDY["task1"],), steps=300, seed=k)
        jobs.append((name, logs, tmp_path / name / "analysis"))
    alone = study_mod.analyze_conditions([(c, logs, tmp_path / f"{c}_alone") for c, logs, _f in jobs], max_parallel=1)
    both = study_mod.analyze_conditions(jobs, max_parallel=2)
    assert list(both) == ["a", "b"]
    strip = lambda r: {k: v for k, v in r.items() if k not in ("out", "timing", "figures")}  # noqa: E731
    for c, _logs, folder in jobs:
        assert strip(both[c]) == strip(alone[c])
        mine, theirs = (json.loads((f / "metrics.json").read_text()) for f in (folder, tmp_path / f"{c}_alone"))
        assert strip(mine) == strip(theirs)
    assert strip(both["a"]) != strip(both["b"])  # the seeds differ: a mix-up would show
    with pytest.raises(UserError, match="max_parallel 0: expected a positive number"):
        study_mod.analyze_conditions(jobs, max_parallel=0)
    with pytest.raises(UserError, match="no-such.mcap"):
        study_mod.analyze_conditions([(c, [tmp_path / "no-such.mcap"], tmp_path / c) for c in ("x", "y")], max_parallel=2)


_INTERRUPTED = """
import signal
import sys
from pathlib import Path
signal.signal(signal.SIGINT, signal.default_int_handler)  # as a terminal's process: a parent in the background may ignore SIGINT
from torobo_sim.runner.study import analyze_conditions
root = Path(sys.argv[1])
pairs = [a.split(":") for a in sys.argv[2:]]  # CONDITION:LOG_FOLDER
analyze_conditions([(c, sorted((root / f).glob("*.mcap")), root / c / "analysis") for c, f in pairs], max_parallel=2)
"""


def test_an_interrupted_side_by_side_analysis_leaves_each_folder_whole_or_absent(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) while two workers analyse:
    the caller stops with KeyboardInterrupt, a condition that had finished keeps its whole
    folder, the one started last (just now) leaves none, no condition not yet started starts
    (the executor's extra queued job did, before), every folder left is whole, and no staging
    folder stays behind. What had finished is read at Ctrl-C, since the order in which the
    workers finish depends on the machine's load."""
    import signal
    import subprocess
    import sys
    import time

    from torobo_sim.analysis import synthetic
    from conftest import STUDY

    synthetic.write_experiment(tmp_path / "logs_small", models=1, tasks=(STUDY["task1"],), steps=200, seed=1)
    synthetic.write_experiment(tmp_path / "logs_big", models=3, tasks=(STUDY["task1"],), steps=1500, seed=1)
    conditions = {"small": "logs_small", "big": "logs_big", "c": "logs_big", "d": "logs_big"}
    for c in conditions:
        (tmp_path / c).mkdir()                                         # a condition's folder, as a study has
    proc = subprocess.Popen([sys.executable, "-c", _INTERRUPTED, str(tmp_path), *(f"{c}:{f}" for c, f in conditions.items())],
                            start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while not (tmp_path / "small" / "analysis").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()[1][-2000:]   # still analysing when the first folder lands
    # which conditions had finished is read just before Ctrl-C, not assumed: under load the big
    # ones' workers can run ahead of the small one's, or finish within the instant of Ctrl-C
    landed = [c for c in conditions if (tmp_path / c / "analysis").exists()]
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    done = [c for c in conditions if (tmp_path / c / "analysis").exists()]
    order = list(conditions)
    started = order[:2 + len(landed)]   # two workers; each landing lets the next job start
    assert "small" in landed and set(landed) <= set(done)
    assert not set(done) - set(started)  # no job that had not started before Ctrl-C starts after it
    assert started[-1] not in done       # the job started last, just now, is interrupted
    for c in done:
        assert {"metrics.json", "report.md", "figures"} <= {p.name for p in (tmp_path / c / "analysis").iterdir()}
    assert not [p for c in conditions for p in (tmp_path / c).iterdir() if p.name != "analysis"]  # no staging left

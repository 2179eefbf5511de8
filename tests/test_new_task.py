"""A new task needs no code: a copy of a shipped task file under a new name, in a folder of its
own (``TOROBO_SIM_TASKS``), gets its Gymnasium ids, runs, calibrates, is analysed, reproduced
and gets its policy fronts, with nothing in the package naming it."""

import json
import os
import subprocess
import sys

import pytest

from torobo_sim import paths
from torobo_sim.cli import main

MODEL = str(paths.MODELS_DIR / "pfsm_seed0.pt")
STEPS = 130  # 100 free steps, then 30 of interaction


@pytest.fixture(scope="module")
def new_task(tmp_path_factory, request):
    folder = tmp_path_factory.mktemp("tasks")
    text = (paths.TASKS_DIR / "task1.toml").read_text()
    assert 'name = "task1"' in text
    (folder / "mytask.toml").write_text(text.replace('name = "task1"', 'name = "mytask"'))
    old = os.environ.get("TOROBO_SIM_TASKS")
    os.environ["TOROBO_SIM_TASKS"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("TOROBO_SIM_TASKS")
    else:
        os.environ["TOROBO_SIM_TASKS"] = old


def test_it_gets_gymnasium_ids(new_task):
    code = ("import gymnasium, torobo_sim.gym as g; ids = g.env_ids(); print(ids);"
            "env = gymnasium.make('torobo_sim/MetaPrior-Mytask-v0', max_steps=3); env.reset(seed=0);"
            "env.step(env.action_space.high); print(env.unwrapped.task.name)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=os.environ.copy(), timeout=300)
    assert r.returncode == 0, r.stderr
    ids, name = r.stdout.strip().splitlines()
    assert ids == "['torobo_sim/Mytask-v0', 'torobo_sim/MetaPrior-Mytask-v0']" and name == "mytask"


def test_it_runs_calibrates_is_analysed_reproduced_and_gets_fronts(new_task, tmp_path):
    assert main(["run", "mytask", "--model", MODEL, "--steps", str(STEPS), "--out", str(tmp_path / "one.mcap")]) == 0
    exp = tmp_path / "exp"
    assert main(["experiment", "mytask", "--models", MODEL, "--steps", str(STEPS), "--out", str(exp)]) == 0
    logs = sorted(exp.rglob("*.mcap"))
    assert len(logs) == 3  # adaptive, fixed-high, fixed-low

    code = main(["calibrate", "mytask", "--models", MODEL, "--steps", str(STEPS), "--work", str(tmp_path / "cal"),
                 "--out", str(tmp_path / "calibrated")])
    assert code in (0, 1)  # a set accepted, or none: the rule ran either way
    details = json.loads((tmp_path / "calibrated" / "mytask_regulation.json").read_text())
    assert details["tried"] and (tmp_path / "calibrated" / "mytask_er.png").is_file()
    assert (new_task / "mytask.toml").read_text().count('name = "mytask"') == 1  # the task file itself unchanged

    assert main(["analyze", str(exp), "--out", str(tmp_path / "analysis")]) == 0
    result = json.loads((tmp_path / "analysis" / "metrics.json").read_text())
    assert set(result["runs"]) == {"mytask"} and result["rules"]["structured_tasks"] == ["mytask"]
    assert set(result["fronts"]) == {"mytask"} and len(result["fronts"]["mytask"]["policies"]) == 3

    assert main(["reproduce", str(exp), "--out", str(tmp_path / "rep"), "--allow-incomplete"]) == 0
    doc = (tmp_path / "rep" / "REPRODUCTION.md").read_text()
    assert "## mytask" in doc and "mytask/adaptive: 1 of 4 models" in doc


def test_a_copy_that_kept_a_shipped_name_is_not_pooled_with_it(tmp_path, capsys):
    """issue 21's weak case: a custom task file named like a shipped task is another task."""
    copy = tmp_path / "copy.toml"
    copy.write_text((paths.TASKS_DIR / "task1.toml").read_text() + "\n# my own variant\n")
    shipped = str(paths.TASKS_DIR / "task1.toml")  # by path: this module points TOROBO_SIM_TASKS elsewhere
    (tmp_path / "logs").mkdir()
    assert main(["run", shipped, "--model", MODEL, "--steps", "5", "--out", str(tmp_path / "logs" / "a.mcap")]) == 0
    assert main(["run", str(copy), "--model", MODEL, "--steps", "5", "--seed", "1",
                 "--out", str(tmp_path / "logs" / "b.mcap")]) == 0
    capsys.readouterr()
    assert main(["analyze", str(tmp_path / "logs"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another task file" in err and "copy.toml" in err
    assert not (tmp_path / "out").exists()

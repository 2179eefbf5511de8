"""Task files: the shipped ones, and one-line errors for bad ones (also through the CLI)."""

import subprocess
import sys
from pathlib import Path

import pytest

from torobo_sim.env.task import load_task
from torobo_sim.errors import UserError
from torobo_sim.motion.primitives import FORBIDDEN, NAMES
from torobo_sim.paths import TASKS_DIR

GOOD = (TASKS_DIR / "task1.toml").read_text()
CLI = [str(Path(sys.executable).with_name("torobo-sim"))]


def test_task1_blocks():
    p = load_task(TASKS_DIR / "task1.toml")
    assert p.total_steps == 3000 and p.data == "pfsm"
    for b in range(10):
        block = range(300 * b, 300 * (b + 1))
        assert all(p.at(t) == ("free", "") for t in block[:100])
        imposed = {p.at(t)[1] for t in block[100:]}
        assert len(imposed) == 1 and imposed <= set(NAMES)
        assert all(p.at(t)[0] == "interaction" for t in block[100:])
    assert {p.at(300 * b + 100)[1] for b in range(10)} == set(NAMES)
    assert 0 < p.regulation.thr_low < p.regulation.thr_high and p.inference.window == 100
    assert p.calibration["regulation"]["accepted"] and p.calibration["human"]["accepted"]


def test_task2_changes_through_forbidden_transitions():
    p = load_task(TASKS_DIR / "task2.toml")
    assert p.total_steps == 3000
    for b in range(10):
        first, second = p.at(300 * b + 100)[1], p.at(300 * b + 200)[1]
        assert (first, second) in FORBIDDEN
        assert p.at(300 * b + 199)[1] == first and p.at(300 * b + 299)[1] == second


def test_task3_is_continuous_guidance():
    p = load_task(TASKS_DIR / "task3.toml")
    assert 900 <= p.total_steps <= 1200 and p.data == "task3"
    assert set(p.phases) == {"interaction"}


def _write(tmp_path, text, name="bad.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


@pytest.mark.parametrize("text, needle", [
    ("[task\nname = 1", "malformed TOML"),
    (GOOD.replace('primitive = ["A", "B",', 'primitive = ["A", "X",'), "unknown primitive 'X'"),
    (GOOD.replace("steps = 100 }", "steps = -100 }"), "steps = -100"),
    (GOOD.replace("steps = 100 }", "steps = 0 }"), "steps = 0"),
    (GOOD.replace("window = 100", ""), "missing field 'window'"),
    (GOOD.replace("seed = 1000", "seed = 1000\nsmell = 3"), "unknown field 'smell'"),
    (GOOD.replace('phase = "free"', 'phase = "rest"'), "phase = 'rest'"),
    (GOOD.replace("repeat = 10", "repeat = 9"), "expected repeat = 9"),
])
def test_bad_task_file_one_line_error(tmp_path, text, needle):
    f = _write(tmp_path, text)
    with pytest.raises(UserError) as e:
        load_task(f)
    msg = str(e.value)
    assert needle in msg and str(f) in msg and "\n" not in msg


def test_missing_task_file(tmp_path):
    with pytest.raises(UserError, match="no such task file"):
        load_task(tmp_path / "nope.toml")


@pytest.mark.parametrize("text, needle", [
    ("[task\nname = 1", "malformed TOML"),
    (GOOD.replace('primitive = ["A", "B",', 'primitive = ["A", "Q",'), "unknown primitive 'Q'"),
    (GOOD.replace("steps = 200,", "steps = -5,"), "steps = -5"),
])
def test_bad_task_file_through_the_cli(tmp_path, text, needle):
    f = _write(tmp_path, text)
    r = subprocess.run([sys.executable, "-m", "torobo_sim.env.task", str(f)], capture_output=True, text=True)
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    r = subprocess.run(CLI + ["run", str(f), "--model", str(tmp_path / "m.pt"), "--out", str(tmp_path / "o.mcap")],
                       capture_output=True, text=True)
    if "cannot import name 'environment'" in r.stderr:
        pytest.skip("torobo-sim run: runner/environment.py not there yet")
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "o.mcap").exists()


def test_record_kinesthetic_cli_rejects_non_positive_steps(tmp_path):
    out = tmp_path / "k.npz"
    r = subprocess.run(CLI + ["record-kinesthetic", "--seed", "1", "--steps", "-3", "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--steps -3" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()

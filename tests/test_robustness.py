"""Nothing lost, nothing mislabelled, nothing silent: one writer per output, crash-safe logs
and ``recover``, the run metadata's checksum, divergence caught at the physics step, a full
disk, custom task files (docs/robustness.md)."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.errors import UserError
from torobo_sim.fileio import lock_path, output_lock
from torobo_sim.logs.reader import read_run
from torobo_sim.logs.writer import CHUNK_STEPS, RunLogWriter

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
CLI = [sys.executable, "-m", "torobo_sim.cli"]


def _one_error_line(err: str) -> str:
    lines = [line for line in err.replace("\r", "\n").splitlines() if "error:" in line]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


# --- one writer per output ----------------------------------------------------------------
def test_a_second_writer_is_refused_naming_the_first(tmp_path):
    out = tmp_path / "x.mcap"
    with output_lock(out):
        assert f"pid {os.getpid()}" in lock_path(out).read_text()
        with pytest.raises(UserError, match=rf"x.mcap: being written by another process \(pid {os.getpid()}"):
            RunLogWriter(out, {"task": "t"})
    assert not list(tmp_path.iterdir())  # lock released and removed, nothing written
    lock_path(out).write_text("pid 1: a killed writer\n")  # a stale lock file holds no lock
    w = RunLogWriter(out, {"task": "t"})
    w.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]


def test_a_writer_refused_before_the_holder_wrote_its_name_waits_for_it(tmp_path):
    """The holder writes its pid just after it takes the lock: a writer refused in between
    waits for that text instead of naming an unknown process."""
    import fcntl
    import threading

    from torobo_sim import fileio

    out = tmp_path / "x.mcap"
    fd = os.open(lock_path(out), os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)  # held, nothing written yet
    late = threading.Timer(0.1, lambda: os.pwrite(fd, b"pid 12345: a slow holder\n", 0))
    late.start()
    try:
        with pytest.raises(UserError, match=r"x.mcap: being written by another process \(pid 12345: a slow holder\)"):
            output_lock(out).acquire()
        assert fileio.lock_holder(out) == "pid 12345: a slow holder"
    finally:
        late.join()
        os.close(fd)


def test_two_concurrent_runs_to_one_out(tmp_path):
    out = tmp_path / "same.mcap"
    procs = {seed: subprocess.Popen(CLI + ["run", "task1", "--model", str(MODEL), "--steps", "60", "--seed", str(seed),
                                           "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for seed in (3, 4)}
    results = {seed: (p.wait(timeout=300), p.communicate()[1]) for seed, p in procs.items()}
    won = [seed for seed, (rc, _) in results.items() if rc == 0]
    assert len(won) == 1, results
    lost = ({3, 4} - set(won)).pop()
    rc, err = results[lost]
    line = _one_error_line(err)
    assert rc == 2 and ("being written by another process (pid" in line or "output file exists" in line), line
    log = read_run(out)  # its metadata checksum holds
    assert log.run["seed"] == won[0] and len(log) == 60 == log.run["steps"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.mcap"]


def test_outputs_must_be_regular_files(tmp_path, capsys):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for target in (fifo, Path("/dev/full")):
        assert main(["run", "task1", "--model", str(MODEL), "--steps", "5", "--out", str(target), "--force"]) == 2
        assert "not a regular file" in _one_error_line(capsys.readouterr().err)
    assert fifo.is_fifo() and Path("/dev/full").is_char_device()


# --- crash-safe logs ----------------------------------------------------------------------
def test_sigkill_then_recover_gives_a_log_analyze_reads(tmp_path, capsys, signalled_run):
    out = tmp_path / "k.mcap"
    _, err = signalled_run(out, signal.SIGKILL)  # 5 s into the run
    partial = next(tmp_path.glob("k.mcap.*.partial"))
    done = max(int(n) for n in re.findall(r"(\d+)/3000", err))  # steps the progress bar had shown
    assert done > 2 * CHUNK_STEPS, err[-500:]
    assert main(["recover", str(partial)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.mcap"]  # the partial and the stale lock gone
    log = read_run(out)
    n = len(log)
    assert list(log.steps["step"]) == list(range(n))
    assert n >= done - CHUNK_STEPS and n % CHUNK_STEPS == 0  # all but at most the last chunk
    assert log.metadata["recovered"]["steps"] == str(n) and log.run["policy"] == "adaptive"
    assert main(["analyze", str(out), "--out", str(tmp_path / "an")]) == 0
    metrics = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert metrics["inputs"][0]["steps"] == n


def test_the_writer_ends_a_chunk_every_chunk_steps_rows(tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "c.mcap"
    w = RunLogWriter(out, {"task": "t"}, chunk_steps=4)
    for t in range(10):
        w.write_step({"step": t, "time": 0.1 * t, "phase": "free", "w": 1.0})
    w.close()
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) == 3  # rows 0-3, 4-7, 8-9


def test_a_bit_flip_in_the_run_metadata_is_caught(tmp_path):
    out = tmp_path / "m.mcap"
    w = RunLogWriter(out, {"task": "task1", "policy": "adaptive", "regulation": {"thr_low": 0.5}})
    w.write_step({"step": 0, "time": 0.0, "phase": "free", "w": 1.0})
    w.close()
    assert read_run(out).run["regulation"] == {"thr_low": 0.5}
    raw = out.read_bytes()
    at = raw.index(b"0.5")
    out.write_bytes(raw[:at] + b"0.7" + raw[at + 3:])
    with pytest.raises(UserError, match="run metadata fails its checksum"):
        read_run(out)


# --- divergence at the physics step ---------------------------------------------------------
def _plant(monkeypatch, cls_name, at_step, at_k, action):
    """Make ``action(data)`` happen in the physics step ``at_k`` of network step ``at_step``."""
    from torobo_sim.human.scripted import ScriptedHuman
    from torobo_sim.robot.controller import ImpedanceController

    cls = {"controller": ImpedanceController, "human": ScriptedHuman}[cls_name]
    real = cls.physics_step
    calls = {"n": -1}

    def physics_step(self, k):
        real(self, k)
        if k == 0:
            calls["n"] += 1
        if calls["n"] == at_step and k == at_k:
            action(self.data if cls_name == "human" else self)

    monkeypatch.setattr(cls, "physics_step", physics_step)


@pytest.mark.parametrize("where, action, fault", [
    ("controller", lambda c: c._ctrl.__setitem__(0, np.nan), "non-finite motor torque"),
    ("human", lambda d: d.xfrc_applied.__setitem__((5, 0), np.inf), "non-finite human force"),
    ("human", lambda d: d.qvel.__setitem__(2, np.nan), "non-finite joint"),
])
def test_planted_nan_gives_the_step_and_time(tmp_path, monkeypatch, capsys, where, action, fault):
    _plant(monkeypatch, where, at_step=7, at_k=12, action=action)
    rc = main(["run", "task1", "--model", str(MODEL), "--steps", "30", "--out", str(tmp_path / "nan.mcap")])
    line = _one_error_line(capsys.readouterr().err)
    assert rc == 2
    # network step 7 starts at 0.7 s; its physics step 13 (k = 12) ends at 0.7 + 13 * 0.002 s
    assert "simulation diverged at network step 7, physics step 13 of 50 (t = 0.726 s)" in line, line
    assert fault in line, line
    assert not list(tmp_path.iterdir())  # no partial, no lock


def test_a_joint_beyond_its_range_is_divergence(tmp_path, monkeypatch, capsys):
    def push(d):
        d.qpos[:] += 1.5  # every joint 1.5 rad on: some far beyond their range

    _plant(monkeypatch, "human", at_step=3, at_k=0, action=push)
    assert main(["run", "task1", "--model", str(MODEL), "--steps", "10", "--out", str(tmp_path / "j.mcap")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert "network step 3, physics step 1 of 50 (t = 0.302 s)" in line and "beyond its range" in line, line
    assert not list(tmp_path.iterdir())


# --- a full disk ----------------------------------------------------------------------------
def _unshare_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "-Urm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"], capture_output=True)
    return r.returncode == 0


@pytest.mark.skipif(not _unshare_works(), reason="needs unshare -Urm (a tmpfs in a user namespace)")
def test_full_disk_is_one_line_and_leaves_nothing(tmp_path):
    """A 400 KB tmpfs, mounted in a user namespace (no root needed): the run's log and the
    analysis outputs fill it; each command ends with one ENOSPC line and no temp file."""
    from torobo_sim.analysis.synthetic import write_log

    n = 400
    log = tmp_path / "in.mcap"
    write_log(log, "task1", "m0", "adaptive", {"w": np.where(np.arange(n) % 100 < 50, 1.0, 0.01),
                                               "phase": np.full(n, "interaction")})
    disk = tmp_path / "disk"
    disk.mkdir()
    py = sys.executable
    script = f"""
mount -t tmpfs -o size=400k tmpfs {disk} || exit 9
{py} -m torobo_sim.cli run task1 --model {MODEL} --steps 300 --out {disk}/r.mcap 2> {tmp_path}/run_err.txt > /dev/null
echo "run rc=$?"
echo "left: $(ls -A {disk})"
dd if=/dev/zero of={disk}/filler bs=1k count=330 2>/dev/null
{py} -m torobo_sim.cli analyze {log} --out {disk}/an 2> {tmp_path}/an_err.txt > /dev/null
echo "analyze rc=$?"
rm {disk}/filler
echo "left: $(cd {disk} && find . -mindepth 1 | sort | tr '\\n' ' ')"
"""
    r = subprocess.run(["unshare", "-Urm", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    out = r.stdout.splitlines()
    assert out[0] == "run rc=2" and out[1] == "left: ", r.stdout + r.stderr
    line = _one_error_line((tmp_path / "run_err.txt").read_text())
    assert "r.mcap: no space left on device (ENOSPC) while writing; nothing was kept" in line, line
    assert out[2] == "analyze rc=2", r.stdout
    line = _one_error_line((tmp_path / "an_err.txt").read_text())
    assert "no space left on device (ENOSPC)" in line, line
    left = out[3].removeprefix("left: ").split()
    assert not [p for p in left if p.rsplit("/", 1)[-1].startswith(".") or p.endswith((".partial", ".lock", ".tmp"))], left


# --- custom task files ----------------------------------------------------------------------
MY_TASK = """[task]
name = "my_task"
description = "a custom task: 30 free steps, then 40 steps of primitive B"
data = "pfsm"

[regulation]
w_high = 1.0
w_low = 0.01
thr_low = 0.005
thr_high = 0.15
temp = 0.002
w_initial = "high"

[inference]
window = 50
iterations = 10
lr = 0.03

[human]
stiffness = 400.0
damping = 40.0
max_force = 140.0
seed = 7

[sensor]
noise_std = 0.01

[controller]
gain_scale = 1.0

[[block]]
segment = [ { phase = "free", steps = 30 }, { phase = "interaction", steps = 40, primitive = "B" } ]
"""


def test_a_custom_task_file_with_a_sensor_section_runs(tmp_path, capsys):
    task = tmp_path / "my_task.toml"
    task.write_text(MY_TASK)
    out = tmp_path / "my.mcap"
    assert main(["run", str(task), "--model", str(MODEL), "--out", str(out)]) == 0
    log = read_run(out)
    run = log.run
    assert run["task"] == "my_task" and run["task_file_name"] == "my_task.toml" and len(log) == 70
    assert run["sensor"]["noise_std"] == 0.01 and run["structured"] is True
    assert not np.allclose(log.steps["q_obs"], log.steps["q_true"])  # the sensor noise acted
    assert main(["run", str(task), "--model", str(MODEL), "--steps", "71", "--out", str(tmp_path / "y.mcap")]) == 2
    assert "my_task.toml has 70 steps" in _one_error_line(capsys.readouterr().err)
    assert main(["analyze", str(out), "--out", str(tmp_path / "an")]) == 0
    metrics = json.loads((tmp_path / "an" / "metrics.json").read_text())
    assert "my_task" in metrics["kpca"] and "my_task" in metrics["regime_effects"]


def test_a_bad_value_in_a_custom_task_names_the_file_and_the_field(tmp_path, capsys):
    task = tmp_path / "my_task.toml"
    task.write_text(MY_TASK.replace("noise_std = 0.01", "noise_std = -0.5"))
    assert main(["run", str(task), "--model", str(MODEL), "--out", str(tmp_path / "x.mcap")]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"{task}: [sensor] noise_std = -0.5: expected a finite number in [0, 1]" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my_task.toml"]

"""The run-log reader on damaged files: every failure is one UserError naming the file."""

import subprocess
import sys

import numpy as np
import pytest

from torobo_sim.errors import UserError
from torobo_sim.logs.reader import read_run
from torobo_sim.logs.writer import RunLogWriter


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "good.mcap"
    w = RunLogWriter(path, {"task": "task1"})
    for t in range(400):
        w.write_step({"step": t, "time": 0.1 * t, "phase": "free", "primitive": "", "w": 1.0,
                      "q_obs": np.full(4, t), "q_target": np.zeros(4), "x_obs": np.zeros(4),
                      "x_pred": np.zeros(4), "recon_error": 0.01, "recon_error_avg": 0.01, "kl_l1": 0.0,
                      "kl_l2": 0.0, "pred_error": 0.0, "excess_torque": 1.0, "human_force": 0.0})
        w.write_states(t, 0.1 * t, 1.0, np.random.default_rng(t).random(60), np.zeros(30))
    w.close()
    return path


def _damaged(good: bytes, kind: str) -> bytes:
    if kind == "tiny":
        return b"junk\n"
    if kind.startswith("cut"):
        return good[:int(len(good) * float(kind[3:]))]
    b = bytearray(good)  # "flip": invert 32 bytes in the middle of the data
    i = len(b) // 2
    b[i:i + 32] = bytes(x ^ 0xFF for x in b[i:i + 32])
    return bytes(b)


@pytest.mark.parametrize("kind", ["tiny", "cut0.001", "cut0.3", "cut0.9", "flip"])
def test_damaged_log_is_one_named_error(good_log, tmp_path, kind):
    bad = tmp_path / f"{kind}.mcap"
    bad.write_bytes(_damaged(good_log.read_bytes(), kind))
    with pytest.raises(UserError, match=str(bad)):
        read_run(bad)


def test_good_log_reads(good_log):
    log = read_run(good_log)
    assert len(log) == 400 and log.states["d_l1"].shape == (400, 60)


@pytest.mark.parametrize("command", ["analyze", "replay"])
def test_cli_names_a_tiny_junk_file(tmp_path, command):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"junk\n")
    out = ["--out", str(tmp_path / ("out" if command == "analyze" else "x.rrd"))]
    r = subprocess.run([sys.executable, "-m", "torobo_sim.cli", command, str(junk)] + out,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and str(junk) in r.stderr and "Traceback" not in r.stderr

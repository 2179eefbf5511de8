"""Security and data safety under hostile input (issue 21): no code from a file, no socket
on the network, no result destroyed. Each case: exit code 2, one line, no marker file, the
folder as it was."""

import hashlib
import os
import pickle
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from torobo_sim import paths
from torobo_sim.cli import main

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
PACKAGE = Path(paths.ROOT) / "torobo_sim"


class Payload:
    """A pickle that would create ``marker`` when unpickled (what an attacker plants)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() and not p.is_symlink()
                                         else "link" if p.is_symlink() else "dir")
            for p in sorted(folder.rglob("*"))}


def _one_line_exit_2(argv, capsys):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


# ------------------------------------------------------------------ no code from data


def test_the_package_never_unpickles_a_file():
    """No ``pickle.load(s)``, ``weights_only=False`` or ``allow_pickle=True`` in the package."""
    banned = re.compile(r"pickle\.loads?\(|weights_only\s*=\s*False|allow_pickle\s*=\s*True|cloudpickle\.loads?\(")
    hits = [f"{p.relative_to(PACKAGE)}:{i}" for p in PACKAGE.rglob("*.py")
            for i, line in enumerate(p.read_text().splitlines(), 1) if banned.search(line)]
    assert not hits, hits
    assert len(list(PACKAGE.rglob("*.py"))) > 50  # the scan saw the package


def test_a_crafted_training_state_is_refused_and_runs_no_code(tmp_path, capsys):
    from torobo_sim.pvrnn.train import train_state_path

    out = tmp_path / f"sec_{os.getpid()}_{time.monotonic_ns()}.pt"
    state = train_state_path(out)
    state.parent.mkdir(parents=True, exist_ok=True)
    marker = tmp_path / "marker"
    torch.save({"model": Payload(marker)}, state)
    try:
        before = _snapshot(tmp_path)
        line = _one_line_exit_2(["train", "--data", "pfsm", "--seed", "0", "--resume", "--epochs", "1",
                                 "--no-progress", "--out", out], capsys)
    finally:
        state.unlink()
    assert "not a training state of this project" in line
    assert not marker.exists()
    assert _snapshot(tmp_path) == before


def test_a_crafted_learn_policy_checkpoint_is_refused_and_runs_no_code(tmp_path, capsys):
    marker = tmp_path / "marker"
    (tmp_path / "p.json.ckpt").write_bytes(pickle.dumps({"es": Payload(marker)}))
    before = _snapshot(tmp_path)
    line = _one_line_exit_2(["learn-policy", "task1", "--lambda", "1", "--budget", "3", "--models", MODEL,
                             "--out", tmp_path / "p.json"], capsys)
    assert "p.json.ckpt: unreadable search checkpoint" in line
    assert not marker.exists()
    assert _snapshot(tmp_path) == before


def test_a_lock_file_planted_as_a_symlink_is_not_followed(tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    os.symlink(victim, tmp_path / "sym.mcap.lock")
    before = _snapshot(tmp_path)
    line = _one_line_exit_2(["run", "task1", "--model", MODEL, "--steps", "2", "--out", tmp_path / "sym.mcap"], capsys)
    assert "sym.mcap.lock: lock file is a symlink" in line
    assert victim.read_text() == "precious\n"
    assert _snapshot(tmp_path) == before
    from torobo_sim.errors import UserError
    from torobo_sim.fileio import output_lock

    with pytest.raises(UserError, match="symlink"):  # the writer's own lock refuses it too
        output_lock(tmp_path / "sym.mcap").acquire()
    assert victim.read_text() == "precious\n"

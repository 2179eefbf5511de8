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


# ------------------------------------------------------------------ loopback by default


def _spec(folder: Path, steps: int) -> Path:
    spec = folder / "spec.toml"
    spec.write_text(f'tasks = ["task1"]\nmodels = [{str(MODEL)!r}]\npolicies = ["adaptive"]\nseeds = [0]\n'
                    f"steps = {steps}\n")
    return spec


def _sweep(spec: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "torobo_sim.cli", "sweep", str(spec), "--out", str(out),
                             "--max-parallel", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _is_loopback(ip: str) -> bool:
    import ipaddress

    a = ipaddress.ip_address(ip.split("%")[0])
    return a.is_loopback or (a.version == 6 and a.ipv4_mapped is not None and a.ipv4_mapped.is_loopback)


def test_a_local_sweep_listens_on_loopback_only(tmp_path):
    """Every listening TCP/UDP socket of the sweep's process tree (the driver, Ray's GCS,
    raylet, agents and workers) is on 127.0.0.1 or ::1 (or ::ffff:127.0.0.1), polled
    through psutil while the sweep runs (what ``ss -ltnp`` shows)."""
    import psutil

    proc = _sweep(_spec(tmp_path, 60), tmp_path / "out")
    seen, names = {}, set()
    try:
        while proc.poll() is None:
            try:
                tree = [psutil.Process(proc.pid), *psutil.Process(proc.pid).children(recursive=True)]
            except psutil.NoSuchProcess:
                break
            for p in tree:
                try:
                    conns = p.net_connections(kind="inet")
                    name = p.name()
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    continue
                for c in conns:
                    if c.status == psutil.CONN_LISTEN or (c.type == 2 and not c.raddr):  # TCP listen, bound UDP
                        seen[(c.laddr.ip, c.laddr.port)] = name
                        names.add(name)
            time.sleep(0.3)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert any("raylet" in n or "gcs" in n for n in names), names  # the poll saw Ray's own processes
    exposed = {addr: name for addr, name in seen.items() if not _is_loopback(addr[0])}
    assert not exposed, f"listening beyond loopback: {exposed}"


def test_two_sweeps_of_the_same_runs_into_two_folders_both_finish(tmp_path):
    spec = _spec(tmp_path, 5)
    procs = [_sweep(spec, tmp_path / name) for name in ("a", "b")]
    results = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, results):
        assert p.returncode == 0, err
        assert "1 done now" in out, out
    for name in ("a", "b"):
        assert len(list((tmp_path / name).glob("*.mcap"))) == 1

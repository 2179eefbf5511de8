"""sweep --address attaches to an existing Ray cluster (`ray start --head` on 127.0.0.1)
instead of starting its own; the cluster is stopped after."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest
import ray  # noqa: F401 - pinned (pyproject.toml): a broken Ray fails here, it is not skipped

from torobo_sim import paths
from torobo_sim.cli import main
from torobo_sim.logs.index import read_index
from torobo_sim.logs.reader import read_run

RAY = Path(sys.executable).with_name("ray")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _group(pgid: int) -> list[int]:
    out = subprocess.run(["ps", "-eo", "pid=,pgid="], capture_output=True, text=True).stdout.split()
    return [int(p) for p, g in zip(out[::2], out[1::2]) if int(g) == pgid]


@pytest.fixture
def head(tmp_path):
    """A one-node Ray cluster of 2 CPUs with its own token (not the user's ~/.ray one)."""
    port = free_port()
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": uuid.uuid4().hex + uuid.uuid4().hex}
    proc = subprocess.Popen([str(RAY), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port),
                             "--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats", "--block"],
                            env=env, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines = []
    for line in proc.stdout:  # until it says it has started
        lines.append(line)
        if "Ray runtime started" in line or proc.poll() is not None:
            break
    assert proc.poll() is None, "".join(lines)
    yield f"127.0.0.1:{port}", env, proc
    os.killpg(proc.pid, signal.SIGTERM)  # stop the cluster: every process of its group
    deadline = time.monotonic() + 3
    while _group(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    if _group(proc.pid):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)


def test_sweep_attaches_to_a_running_cluster(head, tmp_path):
    address, env, _proc = head
    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
tasks = ["task1"]
models = [{str(paths.MODELS_DIR / 'pfsm_seed0.pt')!r}]
policies = ["adaptive", "fixed-low"]
seeds = [0]
steps = 20
""")
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "torobo_sim.cli", "sweep", str(spec), "--out", str(out),
                          "--address", address], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    port = address.split(":")[1]
    assert f":{port} (2 CPUs)" in res.stderr  # the head's GCS and CPUs, not a new local Ray
    rows = read_index(out)[0]
    assert len(rows) == 2 and {r["status"] for r in rows} == {"done"}
    assert all(len(read_run(out / r["path"])) == 20 for r in rows)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o2"), "--address", f"127.0.0.1:{free_port()}"]) == 2
    assert not (tmp_path / "o2").exists()

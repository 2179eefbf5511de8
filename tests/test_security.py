"""Security and data safety under hostile input (issue 21): no code from a file, no socket
on the network, no result destroyed. Each case: exit code 2, one line, no marker file, the
folder as it was."""

import contextlib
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


def _sweep(spec: Path, out: Path, max_parallel: int = 1) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "torobo_sim.cli", "sweep", str(spec), "--out", str(out),
                             "--max-parallel", str(max_parallel)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _is_loopback(ip: str) -> bool:
    import ipaddress

    a = ipaddress.ip_address(ip.split("%")[0])
    return a.is_loopback or (a.version == 6 and a.ipv4_mapped is not None and a.ipv4_mapped.is_loopback)


def test_a_local_sweep_listens_on_loopback_only(tmp_path):
    """Every listening TCP/UDP socket of the sweep's process tree (the driver, Ray's GCS,
    raylet, agents and workers) is on 127.0.0.1 or ::1 (or ::ffff:127.0.0.1), polled
    through psutil while the sweep runs (what ``ss -ltnp`` shows). --max-parallel beyond the
    machine's CPUs is capped, with a note."""
    import psutil

    proc = _sweep(_spec(tmp_path, 60), tmp_path / "out", max_parallel=10_000)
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
    assert f"note: 10000 runs at once asked for, this machine has {os.cpu_count()} CPUs" in err
    assert any("raylet" in n or "gcs" in n for n in names), names  # the poll saw Ray's own processes
    exposed = {addr: name for addr, name in seen.items() if not _is_loopback(addr[0])}
    assert not exposed, f"listening beyond loopback: {exposed}"


def test_a_sigkilled_sweep_leaves_no_ray_process_behind(tmp_path):
    """SIGKILL to the driver while its runs are under way: every process of its Ray (GCS,
    raylet, agents, workers; noted while the driver lived) is gone soon after."""
    import signal

    import psutil

    proc = _sweep(_spec(tmp_path, 1000), tmp_path / "out")
    seen, deadline = {}, time.monotonic() + 120  # pid -> (process, name), noted while the driver lives

    def note():
        for p in psutil.Process(proc.pid).children(recursive=True):
            with contextlib.suppress(psutil.Error):
                seen[p.pid] = (seen.get(p.pid, (p,))[0], p.name())  # the name as it is now (workers rename)

    while time.monotonic() < deadline and not any("StopSignal" in name for _, name in seen.values()):
        note()  # until Ray is up and the sweep's actor started
        time.sleep(0.2)
    for _ in range(10):  # a run under way
        time.sleep(0.2)
        note()
    assert proc.poll() is None, "the sweep ended before it could be killed"
    proc.kill()
    proc.communicate()
    assert any("raylet" in name for _, name in seen.values()), seen
    deadline = time.monotonic() + 30  # Ray's agents alone outlived the driver by minutes

    def running():
        return [(p, name) for p, name in seen.values() if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]

    alive = running()
    while alive and time.monotonic() < deadline:
        time.sleep(0.5)
        alive = running()
    for p, _ in alive:  # (cleanup only; the assertion fails the test)
        with contextlib.suppress(psutil.Error):
            p.kill()
    assert not alive, [name for _, name in alive]


SPEC_MISTAKE = """
import sys
from torobo_sim.cli import main
rc = main(["sweep", sys.argv[1], "--out", sys.argv[2]])
print(rc, "torch" in sys.modules, "ray" in sys.modules)
"""


def test_a_mistake_in_a_sweep_spec_is_named_before_torch_and_ray_load(tmp_path):
    spec = tmp_path / "spec.toml"
    spec.write_text(_spec(tmp_path, 5).read_text() + 'colour = "red"\n')
    proc = subprocess.run([sys.executable, "-c", SPEC_MISTAKE, str(spec), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60)
    assert proc.stdout.split() == ["2", "False", "False"], proc.stdout + proc.stderr
    assert "unknown key 'colour'" in proc.stderr and not (tmp_path / "out").exists()


def test_two_sweeps_of_the_same_runs_into_two_folders_both_finish(tmp_path):
    spec = _spec(tmp_path, 5)
    procs = [_sweep(spec, tmp_path / name) for name in ("a", "b")]
    results = [p.communicate(timeout=300) for p in procs]
    for p, (out, err) in zip(procs, results):
        assert p.returncode == 0, err
        assert "1 done now" in out, out
    for name in ("a", "b"):
        assert len(list((tmp_path / name).glob("*.mcap"))) == 1


# ------------------------------------------------------------------ results never destroyed


def test_an_interrupted_run_under_force_is_written_beside_the_old_log(tmp_path):
    """Ctrl-C during ``run --force`` onto a finished log: the old log stays as it was, the
    interrupted one is ``NAME.interrupted.mcap`` beside it."""
    import signal

    from torobo_sim.logs.reader import read_metadata

    out = tmp_path / "good.mcap"
    out.write_bytes(b"a finished log")
    proc = subprocess.Popen([sys.executable, "-m", "torobo_sim.cli", "run", "task1", "--model", str(MODEL),
                             "--out", str(out), "--force"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not list(tmp_path.glob("good.mcap.*.partial")) and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(1.5)  # a few chunks into the run
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert out.read_bytes() == b"a finished log"
    beside = tmp_path / "good.interrupted.mcap"
    assert "interrupted" in read_metadata(beside)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["good.interrupted.mcap", "good.mcap"]


def test_the_writer_finishes_an_interrupted_log_beside_an_existing_one(tmp_path):
    from torobo_sim.logs import schema
    from torobo_sim.logs.writer import RunLogWriter

    out = tmp_path / "r.mcap"
    out.write_bytes(b"old")
    w = RunLogWriter(out, {"task": "task1"}, force=True)
    w.add_metadata(schema.INTERRUPTED_METADATA, {"reason": "signal"})
    assert w.close() == tmp_path / "r.interrupted.mcap" == w.final_path
    assert out.read_bytes() == b"old"
    w = RunLogWriter(out, {"task": "task1"}, force=True)  # a finished run under force replaces it
    assert w.close() == out and out.read_bytes() != b"old"


@pytest.fixture
def immutable(tmp_path):
    """A file with the immutable attribute (``chattr +i``; skipped where that is not allowed)."""
    f = tmp_path / "frozen.mcap"
    f.write_bytes(b"frozen")
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(f)], capture_output=True).returncode:
        pytest.skip("chattr +i is not available here")
    yield f
    subprocess.run(["chattr", "-i", str(f)], check=True)


def test_an_immutable_target_under_force_is_refused_before_the_run(immutable, capsys):
    line = _one_line_exit_2(["run", "task1", "--model", MODEL, "--steps", "3", "--out", immutable, "--force"], capsys)
    assert "frozen.mcap: the file is immutable" in line
    assert sorted(p.name for p in immutable.parent.iterdir()) == ["frozen.mcap"]


def test_analyze_force_replaces_its_whole_folder(tmp_path):
    from torobo_sim.analysis.synthetic import write_log

    n = 60
    for m in ("m0", "m1"):
        write_log(tmp_path / "logs" / f"{m}.mcap", "task1", m, "adaptive",
                  {"w": np.ones(n), "phase": np.full(n, "interaction")})
    out = tmp_path / "an"
    out.mkdir()
    (out / "old_figure.png").write_bytes(b"from an earlier analysis")
    (out / "metrics.json").write_text("{}\n")
    assert main(["analyze", str(tmp_path / "logs"), "--out", str(out), "--force"]) == 0
    assert not (out / "old_figure.png").exists() and (out / "report.md").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["an", "logs"]  # no staged or old folder left


# ------------------------------------------------------------------ replay: a full disk, SIGINT


@pytest.fixture(scope="module")
def a_log(tmp_path_factory):
    from torobo_sim.analysis.synthetic import write_log

    log = tmp_path_factory.mktemp("replay") / "run.mcap"
    n = 3000
    write_log(log, "task1", "m0", "adaptive", {"w": np.ones(n), "phase": np.full(n, "interaction")})
    return log


REPLAY_UNDER_LIMIT = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)          # EFBIG instead of a kill at the limit
resource.setrlimit(resource.RLIMIT_FSIZE, (20000, 20000))  # a disk that is full after 20 KB
from torobo_sim.cli import main
sys.exit(main(["replay", sys.argv[1], "--out", sys.argv[2]]))
"""


def test_replay_onto_a_full_disk_ends_with_one_line_and_leaves_nothing(a_log, tmp_path):
    out = tmp_path / "run.rrd"
    proc = subprocess.run([sys.executable, "-c", REPLAY_UNDER_LIMIT, str(a_log), str(out)],
                          capture_output=True, text=True, timeout=60)  # a hang fails here
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and "run.rrd: file too large (EFBIG) while writing" in lines[0], proc.stderr
    assert list(tmp_path.iterdir()) == []


REPLAY_SLOW = """
import signal, sys, time
# SIGINT deliverable whatever this test's parent inherited (a shell's background job starts with
# SIGINT ignored, and Python then installs no handler): what is tested is what replay does on it
signal.signal(signal.SIGINT, signal.default_int_handler)
from torobo_sim.replay import recording
real = recording.log_run
def slow(rec, path, *args):  # a long replay: the recording is encoded, then much more would follow
    info = real(rec, path, *args)
    print("encoded", file=sys.stderr, flush=True)
    time.sleep(60)
    return info
recording.log_run = slow
from torobo_sim.cli import main
sys.exit(main(["replay", sys.argv[1], "--out", sys.argv[2]]))
"""


def test_sigint_stops_a_replay_and_leaves_no_temp_file_or_lock(a_log, tmp_path):
    import signal

    out = tmp_path / "run.rrd"
    proc = subprocess.Popen([sys.executable, "-c", REPLAY_SLOW, str(a_log), str(out)],
                            stderr=subprocess.PIPE, text=True)
    assert proc.stderr.readline().strip() == "encoded"
    proc.send_signal(signal.SIGINT)
    # A replay that ignores SIGINT finishes its 60 s sleep and exits 0: the return code fails it.
    # The wait is long only for a cold, loaded machine (a fresh clone's first run timed out at 30 s).
    err = proc.communicate(timeout=150)[1]
    assert proc.returncode == 130, err
    assert list(tmp_path.iterdir()) == []

"""Every log names the code that made it (its ``provenance`` record), its message times are
the simulated clock offset to its creation time, and the readers give the simulated times back."""

import datetime as dt

import numpy as np
from mcap.reader import make_reader

from torobo_sim import __version__, paths
from torobo_sim.analysis.synthetic import write_simulated
from torobo_sim.logs import provenance, schema
from torobo_sim.logs.reader import read_metadata, read_run, read_transforms
from torobo_sim.logs.recover import recover
from torobo_sim.logs.writer import RunLogWriter
from torobo_sim.numerics import NUMERICS_VERSION


def test_a_log_carries_its_provenance(tmp_path):
    log = write_simulated(tmp_path / "a.mcap", "task1", "pfsm_seed0", "adaptive", steps=30, robot=True)
    meta = read_metadata(log)
    prov = meta[schema.PROVENANCE_METADATA]
    assert set(prov) == set(provenance.PROVENANCE_FIELDS)
    assert prov["numerics_version"] == str(NUMERICS_VERSION) and prov["package_version"] == __version__
    assert len(prov["git_commit"]) == 40 and prov["git_dirty"] in ("true", "false")  # this checkout is one
    assert prov["numpy_version"] == np.__version__
    created = dt.datetime.fromisoformat(prov["created_utc"].replace("Z", "+00:00")[:26] + "+00:00")
    assert abs((dt.datetime.now(dt.timezone.utc) - created).total_seconds()) < 600
    assert int(prov["time_offset_ns"]) // 10**9 == int(created.timestamp())
    assert set(meta[schema.RUN_METADATA]) >= {"run_key", "version", "seed"}  # the run record as it was


def test_message_times_are_offset_and_readers_give_the_simulated_times(tmp_path):
    log = write_simulated(tmp_path / "a.mcap", "task1", "pfsm_seed0", "adaptive", steps=40, robot=True)
    offset = provenance.time_offset_ns(read_metadata(log))
    assert offset > 1_600_000_000 * 10**9  # a real date, not 1970
    steps = read_run(log).steps
    _names, times, _pos, _quat = read_transforms(log)
    assert np.array_equal(times, steps["time"])  # exactly the step times
    with open(log, "rb") as f:
        msgs = [(m.log_time, m.publish_time) for _s, c, m in make_reader(f).iter_messages(topics=[schema.STEP_TOPIC])]
    assert [lt for lt, _ in msgs] == [int(round(t * 1e9)) + offset for t in steps["time"]]
    assert all(lt == pt for lt, pt in msgs)


def test_same_seed_same_step_records_different_provenance(tmp_path):
    a = write_simulated(tmp_path / "a.mcap", "task1", "pfsm_seed0", "adaptive", steps=30, seed=3)
    b = write_simulated(tmp_path / "b.mcap", "task1", "pfsm_seed0", "adaptive", steps=30, seed=3)
    ra, rb = read_run(a), read_run(b)
    for name in ra.steps:
        assert np.array_equal(ra.steps[name], rb.steps[name], equal_nan=ra.steps[name].dtype.kind == "f"), name
    assert ra.metadata[schema.RUN_METADATA] == rb.metadata[schema.RUN_METADATA]


def test_without_git_the_log_says_so(tmp_path, monkeypatch, request):
    provenance.git_state.cache_clear()  # read once per process: clear it around this test
    request.addfinalizer(provenance.git_state.cache_clear)
    monkeypatch.setattr(paths, "ROOT", tmp_path)  # no repository here
    assert provenance.git_state() == (provenance.NOT_A_CHECKOUT, provenance.UNKNOWN, "")
    provenance.git_state.cache_clear()
    monkeypatch.setenv("PATH", str(tmp_path))  # no git at all
    rec = provenance.provenance_record()
    assert rec["git_commit"] == provenance.NOT_A_CHECKOUT and rec["numerics_version"] == str(NUMERICS_VERSION)


def test_a_dirty_checkout_names_its_changed_files(tmp_path, monkeypatch, request):
    import subprocess

    provenance.git_state.cache_clear()
    request.addfinalizer(provenance.git_state.cache_clear)
    git = lambda *a: subprocess.run(["git", "-C", str(tmp_path), *a], check=True, capture_output=True)  # noqa: E731
    git("init", "-q")
    for name in ("code.py", "doc.md", "other.md"):
        (tmp_path / name).write_text("x\n")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "c")
    monkeypatch.setattr(paths, "ROOT", tmp_path)
    assert provenance.git_state()[1:] == ("false", "")
    (tmp_path / "doc.md").write_text("y\n")
    (tmp_path / "untracked.py").write_text("y\n")  # untracked files are not the checkout's code
    provenance.git_state.cache_clear()
    assert provenance.git_state()[1:] == ("true", "doc.md")
    monkeypatch.setattr(provenance, "MAX_DIRTY_PATHS", 1)
    (tmp_path / "code.py").write_text("y\n")
    provenance.git_state.cache_clear()
    assert provenance.git_state()[2] == "code.py,+1 more"


def test_a_recovered_log_keeps_provenance_and_times(tmp_path):
    w = RunLogWriter(tmp_path / "k.mcap", {"run_key": "x", "log_schema": schema.LOG_SCHEMA}, chunk_steps=5)
    for t in range(12):
        w.write_step({"step": t, "time": t / 10, "w": 1.0})
        w.write_transforms(t, t / 10, ["a"], [[0, 0, 0]], [[1, 0, 0, 0]])
    w.flush()
    partial = w.partial_path
    w._file.close()  # killed: no footer
    w._lock.release()
    res = recover(partial)
    assert res["steps"] >= 10
    assert read_metadata(res["path"])[schema.PROVENANCE_METADATA] == w.provenance
    _n, times, _p, _q = read_transforms(res["path"])
    assert np.array_equal(times, np.arange(len(times)) / 10)

"""Closed-loop runner: the log, the switching, pred_error, determinism,
interruption and bad input."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.logs import schema
from torobo_sim.logs.reader import read_joint_states, read_run, read_transforms
from torobo_sim.robot.joints import denormalise, normalise
from torobo_sim.runner.closed_loop import run_episode

MODEL = paths.MODELS_DIR / "pfsm_seed0.pt"
CLI = [sys.executable, "-m", "torobo_sim.cli"]


@pytest.fixture(scope="module")
def demo_log(tmp_path_factory):
    """The first 420 steps of Task 1: free generation, one imposed primitive, free again."""
    out = tmp_path_factory.mktemp("run") / "task1.mcap"
    res = run_episode("task1", MODEL, policy="adaptive", seed=0, steps=420, out_path=out)
    return res, read_run(out)


def test_log_fields_read_back_with_mcap(demo_log):
    res, _ = demo_log
    with open(res.path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        rows = [m for _s, _c, _m, m in reader.iter_decoded_messages(topics=[schema.STEP_TOPIC])]
        topics = {c.topic for c in reader.get_summary().channels.values()}
        meta = {m.name for m in reader.iter_metadata()}
    assert len(rows) == res.steps == 420
    assert {schema.STEP_TOPIC, schema.STATES_TOPIC, schema.TF_TOPIC} <= topics
    assert {"run", "geometry"} <= meta
    col = {name: np.array([list(getattr(r, name)) for r in rows]) for name in ("q_obs", "q_target", "x_obs", "x_pred")}
    col.update({name: np.array([getattr(r, name) for r in rows]) for name in (
        "w", "recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque", "human_force")})
    assert [r.step for r in rows] == list(range(420))
    assert all(v.shape == (420, 4) for k, v in col.items() if k in ("q_obs", "q_target", "x_obs", "x_pred"))
    phase = np.array([r.phase for r in rows])
    assert phase[0] == "free" and phase[150] == "interaction" and set(phase) == {"free", "interaction"}
    reg = read_run(res.path, states=False).run["regulation"]
    assert set(col["w"]) == {reg["w_high"], reg["w_low"]}  # adaptive: both meta-priors, nothing else
    # Ideal sensors: X_t is the observed angles normalised; the target is the prediction denormalised.
    np.testing.assert_array_equal(col["x_obs"], normalise(col["q_obs"]))
    np.testing.assert_array_equal(col["q_target"], denormalise(col["x_pred"]))
    # pred_error: the prediction made at t against X_{t+1}, read after row t's env step, so
    # every row has one (the last too); X_{t+1} is row t + 1's x_obs.
    assert np.isfinite(col["pred_error"]).all()
    np.testing.assert_allclose(col["pred_error"][:-1], np.abs(col["x_pred"][:-1] - col["x_obs"][1:]).mean(axis=1),
                               rtol=1e-12, atol=0.0)
    assert (col["human_force"][phase == "free"] == 0).all() and col["human_force"][phase == "interaction"].max() > 1.0
    for name in ("recon_error", "recon_error_avg", "excess_torque", "human_force", "pred_error"):
        assert (col[name] >= 0).all() and col[name].max() > 0, name
    assert (col["kl_l1"] > -1e-12).all() and (col["kl_l2"] > -1e-12).all()


def test_w_switches_low_under_imposed_primitive_and_back(demo_log):
    _, log = demo_log
    w, phase = log.steps["w"], log.steps["phase"]
    w_high, w_low = log.run["regulation"]["w_high"], log.run["regulation"]["w_low"]
    inter = np.flatnonzero(phase == "interaction")
    # After the window's first steps (E_r over a few samples is noisy), free generation stays high.
    assert np.mean(w[20:100] == w_high) > 0.9
    assert np.mean(w[inter] == w_low) > 0.25, "w did not go low while the human imposed a primitive"
    first_low = np.flatnonzero(w == w_low)[0]
    assert phase[first_low] == "interaction"
    assert np.any(w[first_low:] == w_high), "w never came back to high"


def test_pred_error_uses_the_next_observation(demo_log):
    _, log = demo_log
    s = log.steps
    expected = np.mean(np.abs(s["x_pred"][:-1] - s["x_obs"][1:]), axis=1)
    np.testing.assert_allclose(s["pred_error"][:-1], expected, rtol=1e-9, atol=1e-12)
    seen = np.mean(np.abs(s["x_pred"][:-1] - s["x_obs"][:-1]), axis=1)
    assert not np.allclose(s["pred_error"][:-1], seen)


def _messages(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [(c.topic, m.log_time, m.data) for _s, c, m in reader.iter_messages()], \
            {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def assert_same_log(a, b, min_messages: int = 1) -> dict:
    """Logs ``a`` and ``b`` are the same run: byte-identical but for the provenance record and
    the message times it offsets (docs/output_files.md). Returns a's metadata records."""
    (msgs_a, meta_a), (msgs_b, meta_b) = _messages(a), _messages(b)
    off_a, off_b = (int(m.pop("provenance")["time_offset_ns"]) for m in (meta_a, meta_b))
    unstamped = ("/torobo/step", "/torobo/states")  # messages without a header stamp: byte-identical
    assert len(msgs_a) >= min_messages
    assert [(t, d) for t, _lt, d in msgs_a if t in unstamped] == [(t, d) for t, _lt, d in msgs_b if t in unstamped]
    assert meta_a == meta_b
    assert [(t, lt - off_a) for t, lt, _d in msgs_a] == [(t, lt - off_b) for t, lt, _d in msgs_b]
    for read in (read_transforms, read_joint_states):  # stamped ones: the same values and simulated times
        for x, y in zip(read(a), read(b)):
            np.testing.assert_array_equal(x, y)
    return meta_a


def test_same_seed_same_log(tmp_path):
    a, b, c = (tmp_path / f"{n}.mcap" for n in "abc")
    for p, seed in ((a, 3), (b, 3), (c, 4)):
        run_episode("task1", MODEL, seed=seed, steps=130, out_path=p)
    meta_a = assert_same_log(a, b, min_messages=130)
    assert _messages(c)[1]["run"]["seeds"] != meta_a["run"]["seeds"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_run_leaves_a_readable_log(tmp_path, sig, signalled_run):
    out = tmp_path / "int.mcap"
    rc, err = signalled_run(out, sig)
    assert rc == 130, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["int.mcap"]
    log = read_run(out)
    assert 0 < len(log) < 3000
    assert list(log.steps["step"]) == list(range(len(log)))
    assert "Traceback" not in err


def _cli(*args):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=120)


def test_unknown_task_is_one_line_error(tmp_path):
    r = _cli("run", "task9", "--model", str(MODEL), "--out", str(tmp_path / "x.mcap"))
    assert r.returncode == 2 and "unknown task 'task9'" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())


def test_checkpoint_for_the_wrong_data(tmp_path):
    import torch

    ckpt = torch.load(MODEL, weights_only=True)
    ckpt["meta"]["data"] = "task3"
    wrong = tmp_path / "wrong.pt"
    torch.save(ckpt, wrong)
    with pytest.raises(UserError, match="trained on 'task3'"):
        run_episode("task1", wrong, steps=10, out_path=tmp_path / "x.mcap")
    assert not list(tmp_path.glob("x.mcap*"))


def test_existing_output_is_not_overwritten(tmp_path):
    out = tmp_path / "exists.mcap"
    out.write_bytes(b"precious")
    r = _cli("run", "task1", "--model", str(MODEL), "--steps", "5", "--out", str(out))
    assert r.returncode == 2 and "exists" in r.stderr and "--force" in r.stderr
    assert out.read_bytes() == b"precious"


def test_unwritable_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    target = ro if os.geteuid() != 0 else Path("/sys")
    with pytest.raises(UserError, match="not writable"):
        run_episode("task1", MODEL, steps=5, out_path=target / "x.mcap")


def test_simulator_nan_discards_the_log(tmp_path, monkeypatch):
    from torobo_sim.runner import episode

    real_make = episode.build_simulation

    def broken_make(*a, **k):
        sim = real_make(*a, **k)
        real_step = sim.step

        def step(q_target):
            if sim.task.step_index >= 7:
                q_target = np.full(4, np.nan)
            return real_step(q_target)

        sim.step = step
        return sim

    monkeypatch.setattr(episode, "build_simulation", broken_make)
    out = tmp_path / "nan.mcap"
    with pytest.raises(UserError, match="NaN|diverged|non-finite"):
        run_episode("task1", MODEL, steps=30, out_path=out)
    assert not list(tmp_path.glob("nan.mcap*"))


def test_log_opens_in_rerun_mcap_importer_with_numeric_columns(demo_log, tmp_path):
    import pyarrow as pa
    from rerun.chunk import RrdReader

    res, _ = demo_log
    rrd = tmp_path / "run.rrd"
    rerun_cli = Path(sys.executable).parent / "rerun"
    r = subprocess.run([str(rerun_cli), "mcap", "convert", str(res.path), "-o", str(rrd)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    rows, struct = 0, None
    for chunk in RrdReader(rrd).store().stream():
        if chunk.entity_path == schema.STEP_TOPIC and not chunk.is_static:
            batch = chunk.to_record_batch()
            col = next(f for f in batch.schema if f.name.endswith("StepRecord:message"))
            struct = col.type.value_type
            rows += chunk.num_rows
    assert rows == res.steps
    assert pa.types.is_struct(struct)
    types = {struct.field(i).name: struct.field(i).type for i in range(struct.num_fields)}
    for name in ("w", "recon_error", "recon_error_avg", "kl_l1", "kl_l2", "pred_error", "excess_torque"):
        assert pa.types.is_floating(types[name]), (name, types[name])
    assert pa.types.is_floating(types["q_obs"].value_type)


def test_task3_run_never_reuses_a_recording_seed(tmp_path):
    from torobo_sim.runner.episode import recording_seeds

    assert recording_seeds() == {101, 102, 103, 104}
    with pytest.raises(UserError, match="kinesthetic training recording"):
        run_episode("task3", paths.MODELS_DIR / "task3_seed0.pt", seed=1, steps=5,
                    out_path=tmp_path / "x.mcap", overrides={"human.seed": 101})
    with pytest.raises(UserError, match="non-negative"):
        run_episode("task3", paths.MODELS_DIR / "task3_seed0.pt", seed=-1, steps=5, out_path=tmp_path / "x.mcap")
    assert not list(tmp_path.iterdir())


def test_unknown_override_field_is_named(tmp_path):
    r = _cli("run", "task1", "--model", str(MODEL), "--steps", "5", "--out", str(tmp_path / "x.mcap"),
             "--set", "regulation.thr_middle=0.1")
    assert r.returncode == 2 and "[regulation] has no field 'thr_middle'" in r.stderr
    assert "Traceback" not in r.stderr and not list(tmp_path.iterdir())


def test_graded_policy_logs_a_continuum_and_counts_regime_switches(tmp_path):
    res = run_episode("task1", MODEL, policy="graded", steps=150, out_path=tmp_path / "g.mcap")
    w = read_run(res.path).steps["w"]
    assert len(np.unique(np.round(w, 6))) > 20 and w.min() >= 0.01 - 1e-12 and w.max() <= 1.0
    high = w >= np.sqrt(1.0 * 0.01)
    logged = int(np.sum(high[1:] != high[:-1]))
    assert res.switches in (logged, logged + 1)  # + the switch into the unlogged step 150


@pytest.mark.parametrize("setting, match", [("human.stiffness=abc", "[human] stiffness = 'abc': expected a finite number"),
                                            ("inference.iterations=2.5", "[inference] iterations = 2.5: expected an integer"),
                                            ("sensor.noise_std=abc", "[sensor] noise_std = 'abc': expected a finite number"),
                                            ("sensor.stuck_joint=1.5", "[sensor] stuck_joint = 1.5: expected an integer")])
def test_override_of_the_wrong_type_is_named(tmp_path, setting, match):
    r = _cli("run", "task1", "--model", str(MODEL), "--steps", "3", "--out", str(tmp_path / "x.mcap"), "--set", setting)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr
    assert not list(tmp_path.iterdir())

"""Unreliable joint sensors between the simulated robot and the network."""

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.logs.reader import read_run
from torobo_sim.runner.closed_loop import run_episode
from torobo_sim.params import SensorParams
from torobo_sim.robot.sensors import JointSensors

Q = np.array([0.5, 0.8, 0.5, 0.8])


def test_ideal_sensors_pass_the_truth_through():
    s = JointSensors(0, SensorParams())
    assert np.array_equal(s.read(Q, 0), Q)


def test_noise_has_the_requested_spread():
    s = JointSensors(1, SensorParams(noise_std=0.02))
    err = np.array([s.read(Q, t) - Q for t in range(5000)])
    np.testing.assert_allclose(err.std(axis=0), 0.02, rtol=0.05)
    assert abs(err.mean()) < 0.002


def test_dropout_repeats_the_previous_reading():
    s = JointSensors(2, SensorParams(dropout=0.3))
    readings = [s.read(Q + 0.001 * t, t) for t in range(2000)]
    repeated = np.mean([np.array_equal(a, b) for a, b in zip(readings[:-1], readings[1:])])
    assert 0.25 < repeated < 0.35


def test_stuck_joint_freezes_from_its_step():
    s = JointSensors(3, SensorParams(stuck_joint=2, stuck_from=10))
    out = np.array([s.read(Q + 0.01 * t, t) for t in range(30)])
    assert np.all(out[10:, 2] == out[10, 2]) and out[9, 2] != out[10, 2]
    np.testing.assert_allclose(out[:, 0], Q[0] + 0.01 * np.arange(30))


@pytest.mark.parametrize("opts, match", [({"noise_std": -1}, "noise_std"), ({"dropout": 1.5}, "dropout"),
                                         ({"stuck_joint": 7}, "stuck_joint"), ({"bias": 1}, "bias")])
def test_bad_sensor_options_are_named(opts, match):
    with pytest.raises(UserError, match=match):
        SensorParams.check(opts, "override ")


def test_run_logs_true_and_seen_angles_under_a_stuck_sensor(tmp_path):
    out = tmp_path / "stuck.mcap"
    run_episode("task1", paths.MODELS_DIR / "pfsm_seed0.pt", steps=60, out_path=out,
                overrides={"sensor.stuck_joint": 0, "sensor.stuck_from": 20})
    s = read_run(out).steps
    assert np.all(s["q_obs"][20:, 0] == s["q_obs"][20, 0])
    assert np.ptp(s["q_true"][20:, 0]) > 0.05
    np.testing.assert_array_equal(s["q_obs"][:20], s["q_true"][:20])


def test_bias_drift_grows_linearly_from_its_step():
    from torobo_sim.robot.sensors import bias_drift

    s = JointSensors(4, SensorParams(drift_joint=1, drift_rate=0.01, drift_from=20))
    out = np.array([s.read(Q, t) - Q for t in range(60)])
    assert np.all(out[:, [0, 2, 3]] == 0) and np.all(out[:21, 1] == 0)
    np.testing.assert_allclose(out[20:, 1], 0.01 * 0.1 * np.arange(40), atol=1e-15)
    assert bias_drift(30, 0.01, 20) == pytest.approx(0.01)


def test_intermittent_failure_freezes_one_joint_in_bursts():
    p = SensorParams(intermittent_joint=3, intermittent_rate=0.05, intermittent_steps=10)
    s = JointSensors(5, p)
    moving = [Q + 0.01 * t for t in range(2000)]
    out = np.array([s.read(q, t) for t, q in enumerate(moving)])
    frozen = np.r_[False, out[1:, 3] == out[:-1, 3]]
    assert np.all(out[:, :3] == np.array(moving)[:, :3])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, frozen.astype(int), 0])))[::2]  # lengths of frozen bursts
    assert len(runs) > 20 and set(runs) <= {9, 10, 19, 20, 29, 30}  # bursts of 10 steps (back to back when one follows)
    assert 0.2 < frozen.mean() < 0.5


def test_new_faults_leave_the_other_faults_draws_unchanged():
    base = SensorParams(noise_std=0.02)
    a = JointSensors(6, base)
    b = JointSensors(6, base.replace(drift_joint=0, drift_rate=0.001))
    for t in range(50):
        qa, qb = a.read(Q, t), b.read(Q, t)
        np.testing.assert_array_equal(qa[1:], qb[1:])

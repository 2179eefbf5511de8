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

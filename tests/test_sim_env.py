"""The dm_control task loop: specs, schedule, human phases, determinism, divergence."""

import dataclasses

import numpy as np
import pytest

from torobo_sim.runner.kinesthetic import record
from torobo_sim.env.task import load_task
from torobo_sim.env.sim import Simulation, SimulationDiverged, make_env
from torobo_sim.errors import UserError
from torobo_sim.motion.primitives import NAMES
from torobo_sim.paths import TASKS_DIR
from torobo_sim.robot.joints import denormalise

CENTRE = denormalise(np.zeros(4))


def _short(name, n):
    p = load_task(TASKS_DIR / f"{name}.toml")
    return dataclasses.replace(p, phases=p.phases[:n], primitives=p.primitives[:n])


def _rollout(env, n, actions=None):
    ts = env.reset()
    out = [ts.observation]
    for t in range(n):
        ts = env.step(CENTRE if actions is None else actions[t])
        out.append(ts.observation)
    return out, ts


def test_specs_and_observation_shapes():
    env = make_env(_short("task1", 3))
    assert env.action_spec().shape == (4,)
    obs, ts = _rollout(env, 3)
    o = obs[-1]
    assert o["q_obs"].shape == (4,) and np.shape(o["excess_torque"]) == ()
    assert o["human_force"].shape == (2,) and o["human_force_vec"].shape == (2, 3)
    assert o["hand_pos"].shape == (2, 3)
    assert ts.last()  # the protocol's 3 steps are the episode
    assert env.physics.data.time == pytest.approx(0.3)  # 3 network steps = 150 physics steps


def test_schedule_free_then_interaction_with_human_force():
    env = make_env(_short("task1", 130))
    assert env.task.schedule(0) == ("free", "") and env.task.schedule(100) == ("interaction", "A")
    obs, _ = _rollout(env, 130)
    free = obs[1:101]
    inter = obs[111:131]
    assert max(o["human_force"].max() for o in free) == 0.0
    assert max(o["excess_torque"] for o in free) < 0.1
    assert min(o["human_force"].min() for o in inter) > 1.0
    assert np.mean([o["excess_torque"] for o in inter]) > 5.0


def test_task3_schedule_names_the_human_primitive():
    env = make_env(_short("task3", 200))
    labels = {env.task.schedule(t)[1] for t in range(200)}
    assert labels <= set(NAMES) and len(labels) >= 2
    assert env.task.schedule(10_000) == ("free", "")


@pytest.mark.parametrize("task", ["task1", "task3"])
def test_same_seed_same_trajectory(task):
    n = 140 if task == "task1" else 60
    rng = np.random.default_rng(0)
    actions = CENTRE + 0.2 * rng.standard_normal((n, 4))
    a, _ = _rollout(make_env(_short(task, n), human_seed=5), n, actions)
    b, _ = _rollout(make_env(_short(task, n), human_seed=5), n, actions)
    for oa, ob in zip(a, b):
        for k in oa:
            assert np.array_equal(oa[k], ob[k]), k
    if task == "task3":
        c, _ = _rollout(make_env(_short(task, n), human_seed=6), n, actions)
        assert not np.allclose(a[-1]["q_obs"], c[-1]["q_obs"])


def test_kinesthetic_recording_is_deterministic_and_moves_the_arm():
    a, meta = record(seed=3, steps=60)
    b, _ = record(seed=3, steps=60)
    c, _ = record(seed=4, steps=60)
    assert np.array_equal(a["x"], b["x"]) and not np.array_equal(a["x"], c["x"])
    assert a["x"].shape == (60, 4) and a["x"].dtype == np.float32
    assert a["x"].std(axis=0).min() > 0.1  # the human moved every observed joint
    corr = [np.corrcoef(a["x"][:, i], a["x_intended"][:, i])[0, 1] for i in range(4)]
    assert min(corr) > 0.5, corr
    with pytest.raises(UserError):
        record(seed=3, steps=0)


def test_divergence_raises_naming_the_step():
    sim = Simulation(_short("task1", 10))
    sim.reset()
    sim.step(CENTRE)
    sim.physics.data.qvel[5] = np.nan
    with pytest.raises(SimulationDiverged, match="network step 1"):
        sim.step(CENTRE)
    assert issubclass(SimulationDiverged, UserError)
    sim.reset()
    with pytest.raises(SimulationDiverged, match="non-finite target"):
        sim.step(np.array([np.nan, 0, 0, 0]))


def test_simulation_facade():
    sim = Simulation(_short("task1", 5))
    o = sim.reset()
    assert o.step == 0 and o.excess_torque == 0.0
    o = sim.step(CENTRE)
    assert o.step == 1 and o.time == pytest.approx(0.1)
    names, pos, quat = sim.link_poses()
    assert len(names) == pos.shape[0] and sim.geometry()
    assert sim.network_hz == 10 and sim.physics_hz == 500

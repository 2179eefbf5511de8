"""The Gymnasium environments (``torobo_sim.gym``): every registered id (two per task file)
passes Gymnasium's own checker, the same seed gives the same episode, and a meta-prior episode
driven by the study's rule through the API is the run ``torobo-sim run`` makes with the same
seed, row for row."""

import math

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import torobo_sim.gym as tg
from torobo_sim.errors import UserError
from torobo_sim.gym.meta_prior_env import RegulatorRule, meta_prior_reward

# Thresholds that make the adaptive rule switch both ways within a few steps of Task 3.
SWITCHY = {"regulation.thr_low": 0.01, "regulation.thr_high": 0.03, "regulation.temp": 0.01}


@pytest.mark.parametrize("env_id", tg.env_ids())
def test_check_env_passes(env_id):
    env = gymnasium.make(env_id, max_steps=6, render_mode="rgb_array")  # its render check included
    check_env(env.unwrapped)
    env.close()


def _episode(env, seed, actions):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return np.concatenate(out)


def test_task_env_same_seed_same_episode_and_seed_moves_the_human():
    env = gymnasium.make("torobo_sim/Task3-v0", max_steps=30)
    actions = [np.full(4, 0.1 * np.sin(k / 3)) for k in range(30)]
    a, b, c = _episode(env, 5, actions), _episode(env, 5, actions), _episode(env, 6, actions)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)  # another seed, another human
    obs, _ = env.reset(seed=5)
    assert env.observation_space.contains(obs)


def test_task_env_reward_is_minus_excess_torque_and_human_pulls():
    env = gymnasium.make("torobo_sim/Task3-v0", max_steps=20)
    env.reset(seed=1)
    rewards, torques = [], []
    for _ in range(20):
        obs, r, term, trunc, info = env.step(np.zeros(4))
        rewards.append(r)
        torques.append(info["excess_torque"])
        assert obs[8] == info["excess_torque"]
    assert trunc and not term
    assert np.allclose(rewards, -np.array(torques))
    assert max(torques) > 1.0  # the human pulls the arms in Task 3


def test_meta_prior_env_same_seed_same_episode():
    env = gymnasium.make("torobo_sim/MetaPrior-Task3-v0", max_steps=15)
    lo, hi = env.action_space.low, env.action_space.high
    actions = [lo if k % 4 < 2 else hi for k in range(14)]
    a, b = _episode(env, 2, actions), _episode(env, 2, actions)
    assert np.array_equal(a, b)


def test_meta_prior_env_bad_input_is_one_line():
    with pytest.raises(UserError, match="max_steps"):
        tg.MetaPriorEnv("task1", max_steps=1)
    with pytest.raises(UserError, match="w0"):
        tg.MetaPriorEnv("task1", max_steps=5, w0=7.0)
    with pytest.raises(UserError, match="thr_hgh"):
        tg.MetaPriorEnv("task1", max_steps=5, overrides={"regulation.thr_hgh": 0.1})


# adaptive through the default normalised action (exact at w_L, w_H); graded's continuous w
# through action="log_w", log w itself.
@pytest.mark.parametrize("policy, action", [("adaptive", "normalised"), ("graded", "log_w")])
def test_rule_through_the_api_equals_torobo_sim_run(tmp_path, policy, action):
    from torobo_sim.cli import main
    from torobo_sim.logs.reader import read_run

    steps, seed = 40, 3
    env = gymnasium.make("torobo_sim/MetaPrior-Task3-v0", max_steps=steps, overrides=SWITCHY, action=action)
    rule = RegulatorRule(env, policy, seed=seed)
    obs, info = env.reset(seed=seed, options={"w0": rule.w0})
    rewards, done = [info["reward_row0"]], False
    while not done:
        obs, r, term, trunc, info = env.step(rule.act(obs))
        rewards.append(r)
        done = term or trunc
    rows = env.unwrapped.rows
    out = tmp_path / "run.mcap"
    sets = [a for k, v in SWITCHY.items() for a in ("--set", f"{k}={v}")]
    assert main(["run", "task3", "--model", "models/task3_seed0.pt", "--policy", policy, "--seed", str(seed),
                 "--steps", str(steps), "--out", str(out), *sets]) == 0
    log = read_run(out).steps
    assert len(rows) == len(log["w"]) == steps
    for name in ("w", "recon_error_avg", "regulator_input", "excess_torque", "pred_error", "kl_l1", "x_pred"):
        assert np.array_equal(np.array([row[name] for row in rows]), log[name]), name
    if policy == "adaptive":
        switches = int(np.sum(np.diff(log["w"]) != 0))
        assert switches >= 4 and set(log["w"]) == {1.0, 0.001}
    expected = [meta_prior_reward(e, p) for e, p in zip(log["excess_torque"], log["pred_error"])]
    assert np.allclose(rewards, expected, rtol=0, atol=1e-12)


def test_action_maps_to_w_exactly_at_the_bounds():
    env = tg.MetaPriorEnv("task3", max_steps=4, action="log_w")
    obs, _ = env.reset(seed=0, options={"w0": "low"})
    assert obs[4] == 0.001
    obs, *_ = env.step(np.array([10.0]))  # beyond log w_H: clipped
    assert obs[4] == 1.0
    obs, *_ = env.step(np.array([math.log(0.001)]))
    assert obs[4] == 0.001
    obs, *_, trunc, _ = env.step(np.array([math.log(0.03)]))
    assert math.isclose(obs[4], 0.03) and trunc
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(np.array([0.0]))


def test_dm_env_observation_spec_before_reset_matches_the_observations():
    from torobo_sim.env.task import load_task
    from torobo_sim.env.sim import make_env
    from torobo_sim.paths import TASKS_DIR

    env = make_env(load_task(TASKS_DIR / "task1.toml"))
    spec = env.observation_spec()  # before any reset: what the dm_control bridges call first
    obs = env.reset().observation
    assert list(spec) == list(obs)
    for name, s in spec.items():
        s.validate(obs[name])
    assert env.action_spec().shape == (4,)

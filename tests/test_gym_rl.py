"""RL-ready environments: the normalised meta-prior action, float32 spaces, the same info
shapes at both levels, model names found from any folder, the one compile line and numba's
cache in a second process, and Stable-Baselines3's PPO (examples/train_ppo.py) without a
warning about the action space."""

import json
import math
import os
import runpy
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import torobo_sim.gym as tg
from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.gym.meta_prior_env import action_from_log_w, log_w_from_action

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_normalised_action_maps_affinely_onto_log_w():
    lo, hi = math.log(0.001), math.log(1.0)
    assert log_w_from_action(-1.0, lo, hi) == lo and log_w_from_action(1.0, lo, hi) == hi  # exact ends
    assert log_w_from_action(0.0, lo, hi) == pytest.approx((lo + hi) / 2)
    assert log_w_from_action(0.5, lo, hi) == pytest.approx(lo + 0.75 * (hi - lo))
    assert log_w_from_action(7.0, lo, hi) == hi and log_w_from_action(-7.0, lo, hi) == lo  # clipped
    for a in (-1.0, -0.3, 0.0, 0.8, 1.0):
        assert action_from_log_w(log_w_from_action(a, lo, hi), lo, hi) == pytest.approx(a, abs=1e-12)


def test_meta_prior_env_default_action_is_normalised_and_log_w_is_an_option():
    env = tg.MetaPriorEnv("task3", max_steps=4)
    assert env.action == "normalised"
    assert env.action_space == gymnasium.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float64)
    obs, _ = env.reset(seed=0, options={"w0": "low"})
    obs, *_ = env.step(np.array([1.0]))
    assert obs[4] == 1.0  # +1: w_H exactly
    obs, *_ = env.step(np.array([0.0]))
    assert obs[4] == pytest.approx(math.sqrt(0.001 * 1.0))  # the middle of log w
    obs, *_ = env.step(np.array([-1.0]))
    assert obs[4] == 0.001
    raw = tg.MetaPriorEnv("task3", max_steps=4, action="log_w")
    assert np.allclose([raw.action_space.low[0], raw.action_space.high[0]], [math.log(0.001), 0.0])
    with pytest.raises(UserError, match="action = 'w'"):
        tg.MetaPriorEnv("task3", max_steps=4, action="w")


@pytest.mark.parametrize("env_id", ["torobo_sim/Task1-v0", "torobo_sim/MetaPrior-Task1-v0"])
def test_float32_spaces(env_id):
    env = gymnasium.make(env_id, max_steps=5, dtype=np.float32)
    assert env.action_space.dtype == np.float32 and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    obs, *_ = env.step(env.action_space.sample())
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gymnasium.make(env_id, max_steps=5, dtype=np.float32).unwrapped, skip_render_check=True)
    assert not [w for w in caught if "precision" in str(w.message)]  # the Box bounds are float32 already
    with pytest.raises(UserError, match="dtype"):
        gymnasium.make(env_id, max_steps=5, dtype=np.int32)


def test_info_keys_have_the_same_shapes_at_both_levels():
    robot = gymnasium.make("torobo_sim/Task1-v0", max_steps=110)
    meta = gymnasium.make("torobo_sim/MetaPrior-Task1-v0", max_steps=110)
    robot.reset(seed=0)
    meta.reset(seed=0)
    for t in range(105):  # into the interaction phase: the human holds the arms
        _, _, _, _, a = robot.step(np.zeros(4))
        _, _, _, _, b = meta.step(np.array([1.0]))
    common = set(a) & set(b)
    assert {"step", "phase", "primitive", "excess_torque", "human_force", "human_intent", "seed"} <= common
    for key in common:
        assert np.shape(a[key]) == np.shape(b[key]), key
        assert type(a[key]) is type(b[key]) or {type(a[key]), type(b[key])} <= {float, np.float64}, key
    assert np.shape(b["human_force"]) == (2,) and np.all(b["human_force"] > 0)
    row = meta.unwrapped.rows[-1]
    assert np.sum(b["human_force"]) == pytest.approx(row["human_force"], rel=1e-12)  # the row keeps the sum
    assert np.shape(b["human_intent"]) == (4,)


def test_model_names_resolve_here_first_then_in_the_package(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    env = tg.MetaPriorEnv("task1", model="pfsm_seed0", max_steps=3)
    assert Path(env.model) == paths.MODELS_DIR / "pfsm_seed0.pt"
    assert Path(tg.MetaPriorEnv("task1", model="pfsm_seed1.pt", max_steps=3).model) == paths.MODELS_DIR / "pfsm_seed1.pt"
    env.reset(seed=0)
    mine = tmp_path / "pfsm_seed0.pt"  # a checkpoint of the same name in the current folder wins
    shutil.copy(paths.MODELS_DIR / "pfsm_seed1.pt", mine)
    assert Path(tg.resolve_model("pfsm_seed0")) == mine.resolve()
    with pytest.raises(UserError, match="no such checkpoint") as e:
        tg.MetaPriorEnv("task1", model="nope_seed9", max_steps=3)
    assert "\n" not in str(e.value) and str(paths.MODELS_DIR) in str(e.value)


PROBE = """
import json, sys, numpy as np, gymnasium, torobo_sim.gym
from torobo_sim.gym.kernels import cache_stats
level = sys.argv[1]
env = gymnasium.make("torobo_sim/Task1-v0" if level == "robot" else "torobo_sim/MetaPrior-Task1-v0", max_steps=4)
env.reset(seed=0)
for _ in range(3):
    env.step(env.action_space.sample())
print(json.dumps(cache_stats(level)))
"""


def _probe(level, env):
    out = subprocess.run([sys.executable, "-c", PROBE, level], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def test_first_process_says_it_compiles_and_a_second_loads_the_cache(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "MUJOCO_GL": "egl"}
    first, err1 = _probe("robot", env)  # an empty cache: the robot-level kernels compile
    lines = [line for line in err1.splitlines() if "compiling kernels" in line]
    assert lines == ["compiling kernels (once, about 5 s)"]
    assert all(misses > 0 for _, misses in first.values())
    second, err2 = _probe("robot", env)
    assert "compiling kernels" not in err2
    assert all(misses == 0 and hits > 0 for hits, misses in second.values()), second


def test_meta_prior_kernels_load_from_the_cache_in_a_second_process():
    env = {**os.environ, "MUJOCO_GL": "egl"}
    _probe("meta_prior", env)  # fills numba's cache if this checkout's is empty
    second, err = _probe("meta_prior", env)
    assert "compiling kernels" not in err
    assert set(second) == {"_optimise", "_physics_steps"}  # the physics' kernels are compiled into _physics_steps
    assert all(misses == 0 and hits > 0 for hits, misses in second.values()), second


def test_sb3_warns_about_the_raw_action_but_not_the_normalised_float32_one():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    def action_warnings(**kwargs):
        env = gymnasium.make("torobo_sim/MetaPrior-Task1-v0", max_steps=6, **kwargs)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            sb3_check_env(env.unwrapped)
        return [str(w.message) for w in caught if "action" in str(w.message).lower()]

    assert action_warnings(action="log_w")  # Box [log w_L, 0], float64: SB3 recommends [-1, 1] and float32
    assert action_warnings(dtype=np.float32) == []


def test_example_ppo_runs_with_a_tiny_budget():
    module = runpy.run_path(str(EXAMPLES / "train_ppo.py"))
    result = module["main"](["--steps", "32", "--n-steps", "32", "--episode", "12"])
    assert result["timesteps"] == 32
    assert result["action_warnings"] == []
    assert -1.0 <= float(result["action"][0]) <= 1.0  # SB3 clips to the normalised Box

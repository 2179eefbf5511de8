"""``torobo_sim/<Task>-v0`` (one per task file): the robot and the scripted human as a Gymnasium env.

One step = one network step (0.1 s) = 50 physics steps of the impedance-controlled robot,
the human acting as the task file's schedule says (the simulation of ``torobo-sim run``,
built by the same ``runner.episode.build_simulation``: the same seeds and joint sensors).

- action: Box [-1, 1]^4, float64 (``dtype=np.float32``: float32 spaces): the normalised target angles of the 4 observed joints
  (left shoulder, left elbow, right shoulder, right elbow; ``robot.joints.denormalise`` maps
  them to radians, the controller clips them to the joint limits). The other 12 joints hold
  their posture.
- observation: Box, float64, 11 values (``OBSERVATION_FIELDS``): joint angles as the
  joint sensors read them (4, rad; the task's ``[sensor]``, ideal by default), joint velocities (4, rad/s), the excess torque of the step (N*m) and the human's force at
  each wrist (2, N), all at the end of the step.
- reward: ``reward_fn(info)`` if given, else -excess torque (N*m): the torque the controller
  spends against the human's imposed motion.
- episode: ``max_steps`` network steps (default: the task file's length), then
  ``truncated`` (a time limit; the state is not terminal). ``reset(seed=S)`` seeds the human
  as ``torobo-sim run --seed S`` does (``human.seed + S``); the same seed gives the same
  episode.
- info: ``step``, ``phase`` and ``primitive`` of the step just run, ``excess_torque``,
  ``human_force`` (2, N), ``human_intent`` (the human's intended normalised 4-vector for the
  end of the step; None while it does not hold the arms) and the episode's ``seed``; the
  keys both levels give have the same shapes at both (``human_force``: one value per wrist).
- render: ``render_mode`` "rgb_array" or "human" (``gym.render``): the robot and the human's
  force arrows, ``render_width`` x ``render_height`` pixels; ``metadata["render_fps"]`` 10,
  the network rate.
- the first environment of a process says "compiling kernels (once, about N s)" when numba's
  cache lacks its kernels (``gym.kernels``).
"""

from __future__ import annotations

from typing import Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from torobo_sim.errors import UserError
from torobo_sim.gym.kernels import announce_compile
from torobo_sim.gym.render import DEFAULT_SIZE, METADATA, EnvView, available_modes

OBSERVATION_FIELDS = ("q_l_shoulder", "q_l_elbow", "q_r_shoulder", "q_r_elbow",
                      "qdot_l_shoulder", "qdot_l_elbow", "qdot_r_shoulder", "qdot_r_elbow",
                      "excess_torque", "human_force_left", "human_force_right")


def episode_length(max_steps, protocol) -> int:
    total = protocol.total_steps if max_steps is None else max_steps
    if isinstance(total, bool) or not isinstance(total, (int, np.integer)) or total < 2:
        raise UserError(f"max_steps = {max_steps!r}: expected an integer >= 2")
    return int(total)


def episode_seed(env: gymnasium.Env, seed: int | None) -> int:
    """The run seed of the next episode: ``seed`` itself, or one drawn from the env's
    ``np_random`` (seeded by the first ``reset(seed=...)``) when it is None."""
    if seed is not None:
        if isinstance(seed, bool) or int(seed) < 0:
            raise UserError(f"seed {seed!r}: must be a non-negative integer")
        return int(seed)
    return int(env.np_random.integers(0, 2**31 - 1))


def check_dtype(dtype) -> type:
    """The spaces' dtype: np.float64 (the default) or np.float32."""
    try:
        dt = np.dtype(dtype)
    except TypeError:
        dt = None
    if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise UserError(f"dtype = {dtype!r}: expected np.float64 or np.float32")
    return dt.type


class TaskEnv(gymnasium.Env):
    """The robot with the scripted human of ``task`` (see the module docstring)."""

    metadata = METADATA

    def __init__(self, task=None, max_steps: int | None = None, overrides: dict | None = None,
                 reward_fn: Callable[[dict], float] | None = None, dtype=np.float64, render_mode: str | None = None,
                 render_width: int = DEFAULT_SIZE[0], render_height: int = DEFAULT_SIZE[1]):
        from torobo_sim.env.task import default_task, load_task

        self.view = EnvView(render_mode, render_width, render_height)
        self.metadata = {**METADATA, "render_modes": available_modes()}  # this machine's (gym.render)
        self.render_mode = render_mode
        self.dtype = check_dtype(dtype)
        self.task = load_task(default_task() if task is None else task, overrides)
        self.max_steps = episode_length(max_steps, self.task)
        self.reward_fn = reward_fn
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=self.dtype)
        inf = np.inf
        low = np.array([-inf] * 8 + [0.0, 0.0, 0.0], dtype=self.dtype)
        self.observation_space = spaces.Box(low, np.full(11, inf, dtype=self.dtype), dtype=self.dtype)
        self._sim = self._obs = None
        self._t = 0
        self.seed_ = None

    @property
    def protocol(self):
        """The task (``env.task.Task``)."""
        return self.task

    def _observe(self, obs) -> np.ndarray:
        return np.concatenate([obs.q_seen, obs.qdot, [obs.excess_torque], obs.human_force]).astype(self.dtype)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from torobo_sim.runner.episode import build_simulation, check_seed

        super().reset(seed=seed)
        self.seed_ = episode_seed(self, seed)
        announce_compile("robot")
        self._sim = build_simulation(self.task, check_seed(self.seed_))
        self._t = 0
        obs = self._obs = self._sim.reset()
        if self.render_mode == "human":
            self.view.show(self.view.frame(self._sim, obs))
        return self._observe(obs), {"step": -1, "seed": self.seed_}

    def step(self, action):
        from torobo_sim.robot.joints import denormalise

        if self._sim is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(4), -1.0, 1.0)
        t = self._t
        obs = self._obs = self._sim.step(denormalise(a))
        phase, primitive = self._sim.schedule(t)
        intent = self._sim.intention(t)
        info = {"step": t, "phase": phase, "primitive": primitive, "excess_torque": obs.excess_torque,
                "human_force": obs.human_force.copy(), "seed": self.seed_,
                "human_intent": intent if np.all(np.isfinite(intent)) else None}
        reward = float(self.reward_fn(info)) if self.reward_fn is not None else -obs.excess_torque
        self._t += 1
        if self.render_mode == "human":
            self.view.show(self.view.frame(self._sim, obs))
        return self._observe(obs), reward, False, self._t >= self.max_steps, info

    def render(self):
        """The frame of the current state ('rgb_array': (H, W, 3) uint8; 'human': shown by
        reset and step, None here; no render_mode: None)."""
        if self.render_mode != "rgb_array":
            return None
        if self._sim is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        return self.view.frame(self._sim, self._obs)

    def close(self):
        self.view.close()

"""``torobo_sim/MetaPrior-<Task>-v0`` (one per task file): choosing the PV-RNN's meta-prior w as
a Gymnasium env, for learning a regulation policy.

The env is the closed loop of ``torobo-sim run`` with the regulator taken out: it is built by
``runner.episode.build_episode`` (the same checks, seeds, simulation, sensors and error
regression) and runs the same step (``Episode.step`` with the agent's w), so
``env.unwrapped.rows`` holds the episode's log rows as ``torobo-sim run`` writes them
(``p_switch`` NaN: no regulator drew a transition). The agent takes the regulator's place:
after the error regression of step t it sees what the regulator reads and chooses w_{t+1}.

- ``reset(seed=S)``: the run seed S (human ``human.seed + S``, inference S + 1, sensors
  S + 2, as ``torobo-sim run --seed S``); step 0 runs under ``w0`` (default the task file's
  ``w_initial``; ``reset(options={"w0": w})`` sets it for one episode) and its observation is
  returned.
- action: Box [log w_L, log w_H] (shape (1,), float64): log w of the next step.
  ``regulator.meta_prior_from_log`` turns it into w (clipped; exactly w_L or w_H at the bounds).
- ``step(action)``: w_{t+1} from the action; one ER step on X_{t+1} under it; the target it
  predicts runs one env step (the human acts as the schedule says); returns step t+1's
  observation and the reward of that env step, the direct consequence of the action.
- observation: Box, float64, ``OBSERVATION_FIELDS`` = (E_r, recon_error, kl_l1, kl_l2, w):
  the E_r the task's regulator reads (the re-fitted window mean, or its online form where the
  task file sets ``er_signal = "online"``; the log's ``regulator_input``), the newest step's
  reconstruction error ||X_t - X_bar_t||^2, the raw (unweighted) KL of each layer at the
  newest step, and the w active at this step.
- reward: ``reward_fn(row)`` if given (``row``: the step's log row), else
  ``meta_prior_reward``: -(excess torque, N*m) - lambda * (prospective prediction error),
  lambda = ``pred_error_weight``, default ``PRED_ERROR_WEIGHT`` = 100 N*m per normalised unit
  (a prediction error of 0.1, about what high w gives under a human's pull, costs as much as
  10 N*m of excess torque).
- episode: ``max_steps`` rows (default the task file's length): reset gives row 0 and each
  step one row, so ``max_steps - 1`` steps, the last ``truncated``. Row 0's reward (no action
  chose its w) is in ``info["reward_row0"]`` of reset.
- info: ``step``, ``phase``, ``primitive``, ``excess_torque``, ``pred_error`` and
  ``human_force`` (both wrists, N) of the row, and ``seed``; the whole row is
  ``env.unwrapped.rows[-1]``.

``RegulatorRule`` is the study's regulator (or graded, fixed-high, fixed-low) as a policy of
this env; driven by it, the env's rows equal those of ``torobo-sim run --policy P --seed S``.
"""

from __future__ import annotations

import math
from typing import Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from torobo_sim import paths
from torobo_sim.env.task import default_task, load_task
from torobo_sim.errors import UserError
from torobo_sim.gym.task_env import episode_length, episode_seed

PRED_ERROR_WEIGHT = 100.0  # lambda, N*m per normalised unit of prediction error
OBSERVATION_FIELDS = ("E_r", "recon_error", "kl_l1", "kl_l2", "w")


def meta_prior_reward(excess_torque: float, pred_error: float, weight: float = PRED_ERROR_WEIGHT) -> float:
    """r_t = -E_t - lambda * e_pred,t: excess torque E_t (N*m) of the env step that executed
    row t's target and the prospective prediction error e_pred,t = mean_i |x_pred_t,i - X_{t+1,i}|."""
    return -float(excess_torque) - float(weight) * float(pred_error)


def default_model(task):
    """The shipped model ``models/<data>_seed0.pt`` for the task's training data."""
    return paths.MODELS_DIR / f"{task.data}_seed0.pt"


class MetaPriorEnv(gymnasium.Env):
    """The closed loop with the meta-prior chosen by the agent (see the module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, task=None, model=None, max_steps: int | None = None, overrides: dict | None = None,
                 pred_error_weight: float = PRED_ERROR_WEIGHT, reward_fn: Callable[[dict], float] | None = None,
                 w0: float | str | None = None):
        self.task = load_task(default_task() if task is None else task, overrides)
        self.model = default_model(self.task) if model is None else model
        self.max_steps = episode_length(max_steps, self.task)
        if not (isinstance(pred_error_weight, (int, float)) and math.isfinite(pred_error_weight)):
            raise UserError(f"pred_error_weight = {pred_error_weight!r}: expected a finite number")
        self.pred_error_weight = float(pred_error_weight)
        self.reward_fn = reward_fn
        self.params = self.task.regulation
        self.window = self.task.inference.window
        self.w0 = self._initial_w(w0)
        lo, hi = math.log(self.params.w_low), math.log(self.params.w_high)
        self.action_space = spaces.Box(lo, hi, shape=(1,), dtype=np.float64)
        inf = np.inf
        self.observation_space = spaces.Box(np.array([0.0, 0.0, -inf, -inf, self.params.w_low]),
                                            np.array([inf, inf, inf, inf, self.params.w_high]), dtype=np.float64)
        self._ep = None
        self.rows: list[dict] = []  # the episode's log rows, one per network step

    @property
    def protocol(self):
        """The task (``env.task.Task``)."""
        return self.task

    def _initial_w(self, w0) -> float:
        p = self.params
        if w0 is None:
            w0 = p.w_initial
        if w0 == "high":
            return float(p.w_high)
        if w0 == "low":
            return float(p.w_low)
        if isinstance(w0, bool) or not isinstance(w0, (int, float)) or not p.w_low <= w0 <= p.w_high:
            raise UserError(f"w0 = {w0!r}: expected 'high', 'low' or a number in [w_low, w_high] "
                            f"= [{p.w_low}, {p.w_high}]")
        return float(w0)

    # --- one row -----------------------------------------------------------------------
    def _run_row(self, w: float):
        """Row t: the episode's step under ``w`` (ER on X_t, its target through one env step, X_{t+1} read)."""
        row = self._ep.step(w=w)
        self.rows.append(row)
        obs = np.array([row["regulator_input"], row["recon_error"], row["kl_l1"], row["kl_l2"], w], dtype=np.float64)
        return obs, row

    def _reward(self, row: dict) -> float:
        if self.reward_fn is not None:
            return float(self.reward_fn(row))
        return meta_prior_reward(row["excess_torque"], row["pred_error"], self.pred_error_weight)

    # --- Gymnasium API -------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from torobo_sim.runner.episode import build_episode

        super().reset(seed=seed)
        self.seed_ = episode_seed(self, seed)
        w0 = self._initial_w((options or {}).get("w0", self.w0))
        self._ep = build_episode(self.task, self.model, seed=self.seed_, steps=self.max_steps, regulated=False)
        self.rows = []
        self._ep.reset()
        obs, row = self._run_row(w0)
        return obs, {**_info(row, self.seed_), "reward_row0": self._reward(row)}

    def step(self, action):
        from torobo_sim.pvrnn.regulator import meta_prior_from_log

        if self._ep is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if self._ep.finished:
            raise gymnasium.error.ResetNeeded("the episode has ended; call reset()")
        log_w = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(log_w):
            raise UserError(f"action log w = {log_w!r}: expected a finite number")
        obs, row = self._run_row(meta_prior_from_log(log_w, self.params))
        return obs, self._reward(row), False, self._ep.finished, _info(row, self.seed_)


def _info(row: dict, seed: int) -> dict:
    """A step's info: NaN-free scalars of its row (Gymnasium's checker compares infos)."""
    return {"step": row["step"], "phase": row["phase"], "primitive": row["primitive"],
            "excess_torque": row["excess_torque"], "pred_error": row["pred_error"],
            "human_force": row["human_force"], "seed": seed}


class RegulatorRule:
    """A meta-prior policy of ``torobo_sim.pvrnn.regulator`` as a policy of ``MetaPriorEnv``:
    ``act(observation) -> action`` applies ``MetaPriorRegulator.decide`` to the observation's
    E_r, exactly as the regulator of ``torobo-sim run --policy P --seed S`` does after each
    ER step (same parameters, same seeded generator, same draws).

        rule = RegulatorRule(env, "adaptive", seed=S)
        obs, info = env.reset(seed=S, options={"w0": rule.w0})
        while True:
            obs, r, terminated, truncated, info = env.step(rule.act(obs))
            ...
    """

    def __init__(self, env: gymnasium.Env, policy: str = "adaptive", seed: int = 0):
        from torobo_sim.pvrnn.regulator import MetaPriorRegulator

        base = env.unwrapped
        regulator_seed = base.task.seeds(seed)["regulator"]
        self.regulator = MetaPriorRegulator(base.params, policy=policy, seed=regulator_seed, window=base.window)
        self.policy = policy
        self.w0 = self.regulator.w  # the w of step 0 under this policy (fixed-low: w_L)

    def act(self, observation) -> np.ndarray:
        e_r, w = float(observation[0]), float(observation[4])
        if w != self.regulator.w:
            raise UserError(f"observation w = {w} but the rule's current w is {self.regulator.w}: "
                            "reset the env with options={'w0': rule.w0} and let only this rule act")
        self.regulator.decide(e_r)
        return np.array([self.regulator.log_w], dtype=np.float64)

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
- action (``action=``): "normalised" (the default) Box [-1, 1] (shape (1,)), mapped
  affinely onto log w of the next step (``log_w_from_action``: -1 is log w_L, +1 log w_H,
  clipped to [-1, 1]); "log_w": Box [log w_L, log w_H], log w itself.
  ``regulator.meta_prior_from_log`` turns log w into w (clipped; exactly w_L or w_H at the
  bounds). Spaces are float64, or float32 with ``dtype=np.float32``.
- model: a checkpoint path, resolved against the current folder first and then the
  package's ``models/`` (``resolve_model``; ".pt" may be left off): ``model="pfsm_seed0"``
  works from any folder. Default: the task's shipped model.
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
- info: ``step``, ``phase``, ``primitive``, ``excess_torque``, ``pred_error``,
  ``human_force`` (2, N: each wrist's force, as the robot-level env gives it; the row's
  ``human_force`` is their sum), ``human_intent`` (4, or None while the human does not hold
  the arms) and ``seed``; the whole row is ``env.unwrapped.rows[-1]``.
- render: ``render_mode`` "rgb_array" or "human" (``gym.render``): the robot, the human's
  force arrows and the border in the colour of the regime of the row's w (green high-w,
  orange low-w; the arrows too); ``metadata["render_fps"]`` 10, the network rate.

``RegulatorRule`` is the study's regulator (or graded, fixed-high, fixed-low) as a policy of
this env; driven by it, the env's rows equal those of ``torobo-sim run --policy P --seed S``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

import gymnasium
import numpy as np
from gymnasium import spaces

from torobo_sim import paths
from torobo_sim import regime as regimes
from torobo_sim.env.task import default_task, load_task
from torobo_sim.errors import UserError
from torobo_sim.gym.kernels import announce_compile
from torobo_sim.gym.render import DEFAULT_SIZE, METADATA, EnvView, available_modes
from torobo_sim.gym.task_env import check_dtype, episode_length, episode_seed

PRED_ERROR_WEIGHT = 100.0  # lambda, N*m per normalised unit of prediction error
OBSERVATION_FIELDS = ("E_r", "recon_error", "kl_l1", "kl_l2", "w")
ACTIONS = ("normalised", "log_w")


def log_w_from_action(a: float, log_w_low: float, log_w_high: float) -> float:
    """The normalised action a in [-1, 1] as log w, affinely:

        u = (clip(a, -1, 1) + 1) / 2,   log w = (1 - u) log w_L + u log w_H

    (exactly log w_L at a = -1 and log w_H at a = +1)."""
    u = (min(max(float(a), -1.0), 1.0) + 1.0) / 2.0
    return (1.0 - u) * log_w_low + u * log_w_high


def action_from_log_w(log_w: float, log_w_low: float, log_w_high: float) -> float:
    """The inverse of ``log_w_from_action``: a = 2 (log w - log w_L) / (log w_H - log w_L) - 1."""
    return 2.0 * (float(log_w) - log_w_low) / (log_w_high - log_w_low) - 1.0


def resolve_model(model) -> Path:
    """A checkpoint path as given, else with ".pt" added, first against the current folder,
    then (for a relative path) in the package's ``models/``; UserError naming both places."""
    given = Path(model)
    names = [given] if given.suffix == ".pt" else [given, Path(f"{given}.pt")]
    places = names + ([] if given.is_absolute() else [paths.MODELS_DIR / n for n in names])
    for p in places:
        if p.is_file():
            return p.resolve()
    raise UserError(f"model {str(model)!r}: no such checkpoint in the current folder ({Path.cwd()}) "
                    f"or in {paths.MODELS_DIR}")


def meta_prior_reward(excess_torque: float, pred_error: float, weight: float = PRED_ERROR_WEIGHT) -> float:
    """r_t = -E_t - lambda * e_pred,t: excess torque E_t (N*m) of the env step that executed
    row t's target and the prospective prediction error e_pred,t = mean_i |x_pred_t,i - X_{t+1,i}|."""
    return -float(excess_torque) - float(weight) * float(pred_error)


def default_model(task):
    """The shipped model ``models/<data>_seed0.pt`` for the task's training data."""
    return paths.MODELS_DIR / f"{task.data}_seed0.pt"


class MetaPriorEnv(gymnasium.Env):
    """The closed loop with the meta-prior chosen by the agent (see the module docstring)."""

    metadata = METADATA

    def __init__(self, task=None, model=None, max_steps: int | None = None, overrides: dict | None = None,
                 pred_error_weight: float = PRED_ERROR_WEIGHT, reward_fn: Callable[[dict], float] | None = None,
                 w0: float | str | None = None, action: str = "normalised", dtype=np.float64,
                 render_mode: str | None = None, render_width: int = DEFAULT_SIZE[0],
                 render_height: int = DEFAULT_SIZE[1]):
        if action not in ACTIONS:
            raise UserError(f"action = {action!r}: expected one of {', '.join(ACTIONS)}")
        self.view = EnvView(render_mode, render_width, render_height)
        self.metadata = {**METADATA, "render_modes": available_modes()}  # this machine's (gym.render)
        self.render_mode, self.action, self.dtype = render_mode, action, check_dtype(dtype)
        self.task = load_task(default_task() if task is None else task, overrides)
        self.model = default_model(self.task) if model is None else resolve_model(model)
        self.max_steps = episode_length(max_steps, self.task)
        if not (isinstance(pred_error_weight, (int, float)) and math.isfinite(pred_error_weight)):
            raise UserError(f"pred_error_weight = {pred_error_weight!r}: expected a finite number")
        self.pred_error_weight = float(pred_error_weight)
        self.reward_fn = reward_fn
        self.params = self.task.regulation
        self.window = self.task.inference.window
        self.w0 = self._initial_w(w0)
        self.log_w_bounds = lo, hi = math.log(self.params.w_low), math.log(self.params.w_high)
        self.action_space = (spaces.Box(-1.0, 1.0, shape=(1,), dtype=self.dtype) if action == "normalised"
                             else spaces.Box(self.dtype(lo), self.dtype(hi), shape=(1,), dtype=self.dtype))
        inf = np.inf
        w_lo, w_hi = self.dtype(self.params.w_low), self.dtype(self.params.w_high)
        if self.dtype is np.float32:  # bounds that the float32 observation of w itself meets
            w_lo, w_hi = np.nextafter(w_lo, np.float32(0)), np.nextafter(w_hi, np.float32(inf))
        self.observation_space = spaces.Box(np.array([0.0, 0.0, -inf, -inf, w_lo], dtype=self.dtype),
                                            np.array([inf, inf, inf, inf, w_hi], dtype=self.dtype), dtype=self.dtype)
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
        obs = np.array([row["regulator_input"], row["recon_error"], row["kl_l1"], row["kl_l2"], w], dtype=self.dtype)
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
        announce_compile("meta_prior")
        self._ep = build_episode(self.task, self.model, seed=self.seed_, steps=self.max_steps, regulated=False)
        self.rows = []
        self._ep.reset()
        obs, row = self._run_row(w0)
        self._show()
        return obs, {**self._info(row), "reward_row0": self._reward(row)}

    def step(self, action):
        from torobo_sim.pvrnn.regulator import meta_prior_from_log

        if self._ep is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        if self._ep.finished:
            raise gymnasium.error.ResetNeeded("the episode has ended; call reset()")
        a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(a):
            raise UserError(f"action {a!r}: expected a finite number")
        log_w = log_w_from_action(a, *self.log_w_bounds) if self.action == "normalised" else a
        obs, row = self._run_row(meta_prior_from_log(log_w, self.params))
        self._show()
        return obs, self._reward(row), False, self._ep.finished, self._info(row)

    def _info(self, row: dict) -> dict:
        """A step's info: NaN-free values of its row (Gymnasium's checker compares infos), the
        shapes of the robot-level env's keys: ``human_force`` per wrist (2,) from the env step
        that completed the row, ``human_intent`` (4,) or None."""
        intent = np.asarray(row["x_human"], dtype=float)
        return {"step": row["step"], "phase": row["phase"], "primitive": row["primitive"],
                "excess_torque": row["excess_torque"], "pred_error": row["pred_error"],
                "human_force": np.asarray(self._ep.obs.human_force, dtype=float).copy(), "seed": self.seed_,
                "human_intent": intent.copy() if np.all(np.isfinite(intent)) else None}

    # --- rendering -----------------------------------------------------------------------
    def _frame(self) -> np.ndarray:
        w = self.rows[-1]["w"]
        rgb = regimes.RGB[regimes.name_of(w, self.params.w_high, self.params.w_low)]
        return self.view.frame(self._ep.sim, self._ep.obs, rgb)

    def _show(self) -> None:
        if self.render_mode == "human":
            self.view.show(self._frame())

    def render(self):
        """The frame of the current state ('rgb_array': (H, W, 3) uint8; 'human': shown by
        reset and step, None here; no render_mode: None)."""
        if self.render_mode != "rgb_array":
            return None
        if self._ep is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        return self._frame()

    def close(self):
        self.view.close()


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

        base = self.env = env.unwrapped
        regulator_seed = base.task.seeds(seed)["regulator"]
        self.regulator = MetaPriorRegulator(base.params, policy=policy, seed=regulator_seed, window=base.window)
        self.policy = policy
        self.w0 = self.regulator.w  # the w of step 0 under this policy (fixed-low: w_L)

    def act(self, observation) -> np.ndarray:
        """The env's action for the rule's next w: log w itself (``action="log_w"``), or its
        normalised form (``action_from_log_w``; exact at w_L and w_H, within rounding between)."""
        e_r, w = float(observation[0]), float(observation[4])
        if w != self.regulator.w and not (self.env.dtype is np.float32 and np.float32(w) == np.float32(self.regulator.w)):
            raise UserError(f"observation w = {w} but the rule's current w is {self.regulator.w}: "
                            "reset the env with options={'w0': rule.w0} and let only this rule act")
        self.regulator.decide(e_r)
        log_w = self.regulator.log_w
        if self.env.action == "normalised":
            return np.array([action_from_log_w(log_w, *self.env.log_w_bounds)], dtype=self.env.dtype)
        return np.array([log_w], dtype=self.env.dtype)

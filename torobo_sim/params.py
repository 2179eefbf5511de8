"""The five parameter sections of a task, each one typed, frozen value (docs/tasks.md).

A section is a table of ``Field`` s (type, default, range; ``torobo_sim.checks``) and one
frozen dataclass built from it. A task file's ``[regulation]``, ``[inference]``,
``[human]``, ``[controller]`` and ``[sensor]`` and the ``--set SECTION.KEY=VALUE``
overrides are merged first and checked once, when the task is loaded
(``torobo_sim.env.task.load_task``); the values are then passed down whole to the code that
uses them: the regulator, error regression, the scripted human, the controller and the
sensor model. Every default lives in its table here, nowhere else.

This module depends on nothing but ``checks`` and ``errors``, so every layer (env, robot,
human, pvrnn, runner) may import it.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

from torobo_sim.checks import Field, check_section
from torobo_sim.errors import UserError


@dataclasses.dataclass(frozen=True)
class Section:
    """A checked parameter section. ``Sub.check(values, where)`` builds one from a task
    file's (or an override's) table, filling the defaults; constructing one directly checks
    it the same way. ``as_dict()`` gives the table back, in the fields' order."""

    NAME: ClassVar[str] = ""
    FIELDS: ClassVar[dict[str, Field]] = {}

    def __post_init__(self):
        check_section("", self.NAME, self.as_dict(), self.FIELDS)
        self._cross_check()

    def _cross_check(self) -> None:
        """Rules between fields (a section that has any overrides this)."""

    @classmethod
    def check(cls, values: dict, where: str = ""):
        """The section of ``values`` (a table; missing optional fields take their defaults).
        ``where`` prefixes errors: ``"tasks/my.toml: "`` or ``"override "``."""
        checked = check_section(where, cls.NAME, values, cls.FIELDS)
        try:
            return cls(**checked)
        except UserError as e:
            raise UserError(f"{where}{e}") from None

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.FIELDS}

    def replace(self, **changes):
        """A copy with ``changes``, checked."""
        return dataclasses.replace(self, **changes)


def _default(fields: dict[str, Field], name: str):
    """The dataclass default of an optional field: its table's."""
    return fields[name].default


# ----------------------------------------------------------------------- [regulation]

ER_SIGNALS = ("refit", "online")

# E_r is a mean squared error of normalised angles, so the thresholds and the temperature
# are >= 0 and at most 10 (beyond any E_r).
REGULATION_FIELDS = {
    "w_high": Field(float, low=0.0, high=1e6, low_open=True),
    "w_low": Field(float, low=0.0, high=1e6, low_open=True),
    "thr_low": Field(float, low=0.0, high=10.0),
    "thr_high": Field(float, low=0.0, high=10.0),
    "temp": Field(float, low=0.0, high=10.0, low_open=True),
    "w_initial": Field(str, choices=("high", "low")),
    "min_dwell": Field(int, default=0, low=0, high=100_000),   # refractory steps after a transition
    "er_signal": Field(str, default="refit", choices=ER_SIGNALS),
    "slope_gain": Field(float, default=0.0, low=-1000.0, high=1000.0),  # g of trend_signal (0: the study's rule)
    "slope_steps": Field(int, default=10, low=1, high=10_000),           # D of trend_signal
    # the regulator reads the precision-weighted E_r (pvrnn/precision.py; false: the study's rule)
    "precision_weighted": Field(bool, default=False),
}


@dataclasses.dataclass(frozen=True)
class RegulationParams(Section):
    """``[regulation]``: the meta-prior rule (``torobo_sim.pvrnn.regulator``)."""

    NAME: ClassVar[str] = "regulation"
    FIELDS: ClassVar[dict[str, Field]] = REGULATION_FIELDS

    w_high: float
    w_low: float
    thr_low: float
    thr_high: float
    temp: float
    w_initial: str                                                   # 'high' or 'low'
    min_dwell: int = _default(REGULATION_FIELDS, "min_dwell")        # 0: the study's rule
    er_signal: str = _default(REGULATION_FIELDS, "er_signal")        # 'refit' (the study's E_r) or 'online'
    slope_gain: float = _default(REGULATION_FIELDS, "slope_gain")    # g of ``trend_signal`` (0: the study's rule)
    slope_steps: int = _default(REGULATION_FIELDS, "slope_steps")    # D of ``trend_signal``
    precision_weighted: bool = _default(REGULATION_FIELDS, "precision_weighted")  # E_r^pi (False: the study's E_r)

    def _cross_check(self) -> None:
        if not self.w_high > self.w_low:
            raise UserError(f"[regulation] w_low = {self.w_low!r}, w_high = {self.w_high!r}: expected 0 < w_low < w_high")
        if not self.thr_high > self.thr_low:
            raise UserError(f"[regulation] thr_low = {self.thr_low!r}, thr_high = {self.thr_high!r}: "
                            "expected thr_low < thr_high")

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(REGULATION_FIELDS)


# The parameters measured in units of E_r (the thresholds and the sigmoid's temperature):
# scaling E_r by c and all three by c leaves every transition probability unchanged.
ER_VALUED = ("thr_low", "thr_high", "temp")


def scale_er_valued(regulation: dict, factor: float) -> dict:
    """The regulation table with its E_r-valued parameters scaled by one factor c > 0:

        Thr_L' = c * Thr_L,   Thr_H' = c * Thr_H,   Temp' = c * Temp

    (c > 1 makes the regulator tolerate a c-times larger E_r before switching to low w)."""
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not (math.isfinite(factor) and factor > 0):
        raise UserError(f"regulation er_scale = {factor!r}: expected a finite number > 0")
    return {**regulation, **{k: float(factor) * float(regulation[k]) for k in ER_VALUED}}


# ----------------------------------------------------------------------- [inference]

# The fast path's numerics (docs/fast_path.md, "float32" and "float64 with a polynomial exp"):
# float64 is the reference numerics every shipped result was made with; float64-fastexp is float64
# arithmetic with exp from a vectorised polynomial instead of libm (last bits differ).
PRECISION_NAMES = ("float64", "float32", "float64-fastexp")
# The window's buffers (A, eps, X and the fast path's per-step states) take about 0.5 KB per
# step of the window: MAX_WINDOW bounds them at a few MB (the study uses 100).
MAX_WINDOW = 10_000
# The gates of online weight adaptation (pvrnn/adapt.py); "off" is the study.
ADAPT_GATES = ("off", "always", "regulated")
INFERENCE_FIELDS = {
    "window": Field(int, low=1, high=MAX_WINDOW),                # T_W
    "iterations": Field(int, low=1, high=10_000),                # ER iterations per network step
    "lr": Field(float, low=0.0, high=1.0, low_open=True),        # Adam's step size on A
    "precision": Field(str, default="float64", choices=PRECISION_NAMES),
    # the ER objective's reconstruction term weighted per joint by the sensory precision
    # (pvrnn/precision.py; false: the study's ER)
    "precision_weighted": Field(bool, default=False),
    # Online adaptation of the weights (pvrnn/adapt.py; docs/method.md, "Online adaptation"; its
    # constants' rule: docs/calibration.md, "Online adaptation"); gate "off": the study.
    "adapt_gate": Field(str, default="off", choices=ADAPT_GATES),
    "adapt_lr": Field(float, default=1e-3, low=0.0, high=1.0, low_open=True),         # eta, on the weights
    "adapt_max_step": Field(float, default=0.01, low=0.0, high=10.0, low_open=True),  # delta: ||dtheta|| <= delta
    "adapt_anchor": Field(float, default=1.0, low=0.0, high=1e6),                     # lambda of the anchor
    "adapt_persist": Field(int, default=20, low=1, high=100_000),                     # N of the regulated gate
}


@dataclasses.dataclass(frozen=True)
class InferenceParams(Section):
    """``[inference]``: error regression (``torobo_sim.pvrnn.inference``)."""

    NAME: ClassVar[str] = "inference"
    FIELDS: ClassVar[dict[str, Field]] = INFERENCE_FIELDS

    window: int
    iterations: int
    lr: float
    precision: str = _default(INFERENCE_FIELDS, "precision")
    precision_weighted: bool = _default(INFERENCE_FIELDS, "precision_weighted")  # sensory-precision-weighted ER
    adapt_gate: str = _default(INFERENCE_FIELDS, "adapt_gate")          # off | always | regulated
    adapt_lr: float = _default(INFERENCE_FIELDS, "adapt_lr")
    adapt_max_step: float = _default(INFERENCE_FIELDS, "adapt_max_step")
    adapt_anchor: float = _default(INFERENCE_FIELDS, "adapt_anchor")
    adapt_persist: int = _default(INFERENCE_FIELDS, "adapt_persist")


# ----------------------------------------------------------------------- [human]

# See docs/calibration.md, "The human", for the reason of each value the task files set.
HUMAN_FIELDS = {
    "stiffness": Field(float, low=0.0, high=5000.0, unit="N/m"),          # K: the person's arm impedance
    "damping": Field(float, low=0.0, high=500.0, unit="N*s/m"),           # D
    "max_force": Field(float, low=0.0, high=1000.0, unit="N"),            # F_max per hand
    "seed": Field(int, low=0, high=2**31 - 1),                            # the schedule's draws (plus the run seed)
    "integral_gain": Field(float, default=0.0, low=0.0, high=1e5, unit="1/(m*s)"),   # K_I (0: off)
    "reaction_delay": Field(float, default=0.0, low=0.0, high=2.0, unit="s"),        # tau_r
    "integral_time": Field(float, default=1.0, low=0.0, high=100.0, low_open=True, unit="s"),  # tau_I
    # The operator seed: with a [human.population], the operator drawn (default: the run seed);
    # without one it must stay unset (docs/operators.md).
    "operator": Field(int, default=None, low=0, high=2**31 - 1),
}

# ``[human.population]``, optional: per key a range [low, high] that one operator's value is drawn
# from, uniformly (``torobo_sim.human.population``; the ranges and their sources:
# docs/operators.md). A key left out keeps the task's value. Each Field bounds both ends of its
# range; the force limit stays within ISO/TS 15066's 140 N (hand and fingers, quasi-static).
ISO_TS_15066_HAND_N = 140.0
POPULATION_FIELDS = {
    "stiffness": Field(float, low=0.0, high=5000.0, unit="N/m"),            # -> [human] stiffness
    "damping": Field(float, low=0.0, high=500.0, unit="N*s/m"),             # -> damping
    "reaction_delay": Field(float, low=0.0, high=2.0, unit="s"),            # -> reaction_delay
    "integral_gain": Field(float, low=0.0, high=1e5, unit="1/(m*s)"),       # -> integral_gain (effort gain)
    "max_force": Field(float, low=0.0, high=ISO_TS_15066_HAND_N, unit="N"),  # -> max_force
    "jitter": Field(float, low=0.0, high=5.0, unit="s"),                    # std of each schedule boundary's shift
    "tremor_amplitude": Field(float, low=0.0, high=20.0, unit="N"),         # per hand
    "tremor_frequency": Field(float, low=0.1, high=25.0, unit="Hz"),
}


@dataclasses.dataclass(frozen=True)
class PopulationParams:
    """``[human.population]``: ``ranges`` ((key, (low, high)), ...) in ``POPULATION_FIELDS``'
    order, the keys the table gives."""

    ranges: tuple

    @classmethod
    def check(cls, table, where: str = "") -> "PopulationParams":
        if not isinstance(table, dict):
            raise UserError(f"{where}[human.population]: expected a table of KEY = [low, high]")
        unknown = sorted(set(table) - set(POPULATION_FIELDS))
        if unknown:
            raise UserError(f"{where}[human.population] unknown field {unknown[0]!r}: expected one of "
                            f"{', '.join(POPULATION_FIELDS)}")
        if not table:
            raise UserError(f"{where}[human.population]: empty: give at least one KEY = [low, high]")
        ranges = []
        for name, f in POPULATION_FIELDS.items():
            if name not in table:
                continue
            v = table[name]
            try:
                if not isinstance(v, list) or len(v) != 2:
                    raise ValueError
                lo, hi = f.convert(v[0]), f.convert(v[1])
                if lo > hi:
                    raise ValueError
            except ValueError:
                raise UserError(f"{where}[human.population] {name} = {v!r}: expected [low, high], low <= high, "
                                f"each {f.expected()}") from None
            ranges.append((name, (lo, hi)))
        return cls(ranges=tuple(ranges))

    def as_dict(self) -> dict:
        return {name: list(r) for name, r in self.ranges}


@dataclasses.dataclass(frozen=True)
class HumanParams(Section):
    """``[human]``: the scripted human (``torobo_sim.human.scripted``)."""

    NAME: ClassVar[str] = "human"
    FIELDS: ClassVar[dict[str, Field]] = HUMAN_FIELDS

    stiffness: float
    damping: float
    max_force: float
    seed: int
    integral_gain: float = _default(HUMAN_FIELDS, "integral_gain")
    reaction_delay: float = _default(HUMAN_FIELDS, "reaction_delay")
    integral_time: float = _default(HUMAN_FIELDS, "integral_time")
    operator: int | None = _default(HUMAN_FIELDS, "operator")
    population: PopulationParams | None = None  # [human.population] (not a field of as_dict)

    def _cross_check(self) -> None:
        if self.operator is not None and self.population is None:
            raise UserError(f"[human] operator = {self.operator}: the task has no [human.population] to draw "
                            "an operator from")

    @classmethod
    def check(cls, values: dict, where: str = ""):
        """As ``Section.check``, with the optional ``population`` sub-table checked apart."""
        if isinstance(values, dict) and "population" in values:
            values = dict(values)
            population = PopulationParams.check(values.pop("population"), where)
            checked = check_section(where, cls.NAME, values, cls.FIELDS)
            try:
                return cls(**checked, population=population)
            except UserError as e:
                raise UserError(f"{where}{e}") from None
        return super().check(values, where)

    def as_dict(self) -> dict:
        """The fields (``operator`` only where it is set: a task without a population records
        [human] as it always has)."""
        d = super().as_dict()
        if d["operator"] is None:
            del d["operator"]
        return d


# ----------------------------------------------------------------------- [controller]

# ``gain_scale`` multiplies every joint's Kp and Kd: a knob for planted changes (the regression
# test halves the gains), allowed a decade either way of the tuned gains. The torque limits keep
# the physics stable far beyond that, but the motors then saturate and the excess torque,
# computed before clipping, stops describing what they exert.
CONTROLLER_FIELDS = {
    "gain_scale": Field(float, default=1.0, low=0.1, high=10.0),
}


@dataclasses.dataclass(frozen=True)
class ControllerParams(Section):
    """``[controller]``, optional: the impedance controller (``torobo_sim.robot.controller``)."""

    NAME: ClassVar[str] = "controller"
    FIELDS: ClassVar[dict[str, Field]] = CONTROLLER_FIELDS

    gain_scale: float = _default(CONTROLLER_FIELDS, "gain_scale")


# ----------------------------------------------------------------------- [sensor]

SENSOR_FIELDS = {
    "noise_std": Field(float, default=0.0, low=0.0, high=1.0, unit="rad"),   # white noise on every reading
    "dropout": Field(float, default=0.0, low=0.0, high=1.0, high_open=True),  # P(a reading is lost, the last repeated)
    "stuck_joint": Field(int, default=None, low=0, high=3),                 # None: no joint stuck
    "stuck_from": Field(int, default=0, low=0, high=10**9),                 # the step it freezes from
    "drift_joint": Field(int, default=None, low=0, high=3),                 # None: no bias drift
    "drift_rate": Field(float, default=0.0, low=-1.0, high=1.0, unit="rad/s"),  # the bias's slope
    "drift_from": Field(int, default=0, low=0, high=10**9),                 # the step the drift starts at
    "intermittent_joint": Field(int, default=None, low=0, high=3),          # None: no intermittent failure
    "intermittent_rate": Field(float, default=0.0, low=0.0, high=1.0, high_open=True),  # P(a failure starts) per step
    "intermittent_steps": Field(int, default=20, low=1, high=100_000),      # how long each failure lasts
    # The sensory-precision estimate (pvrnn/precision.py; docs/method.md, section 8; its constants'
    # rule: docs/calibration.md, "Sensory precision"). It runs, and is logged on /torobo/precision,
    # when ``precision_log`` is true or either use of it ([regulation]/[inference]
    # precision_weighted) is on; off by default.
    "precision_log": Field(bool, default=False),
    "precision_sigma2": Field(float, default=0.01, low=0.0, high=10.0, low_open=True),  # sigma^2 (normalised units^2)
    "precision_delta0": Field(float, default=0.02, low=0.0, high=10.0, low_open=True),  # delta_0 (normalised units)
    "precision_steps": Field(int, default=10, low=1, high=100_000),                    # N_v: the EMA's time constant
}


@dataclasses.dataclass(frozen=True)
class SensorParams(Section):
    """``[sensor]``, optional: the joint sensors' fault model (``torobo_sim.robot.sensors``);
    all off by default (ideal sensors)."""

    NAME: ClassVar[str] = "sensor"
    FIELDS: ClassVar[dict[str, Field]] = SENSOR_FIELDS

    noise_std: float = _default(SENSOR_FIELDS, "noise_std")
    dropout: float = _default(SENSOR_FIELDS, "dropout")
    stuck_joint: int | None = _default(SENSOR_FIELDS, "stuck_joint")
    stuck_from: int = _default(SENSOR_FIELDS, "stuck_from")
    drift_joint: int | None = _default(SENSOR_FIELDS, "drift_joint")
    drift_rate: float = _default(SENSOR_FIELDS, "drift_rate")
    drift_from: int = _default(SENSOR_FIELDS, "drift_from")
    intermittent_joint: int | None = _default(SENSOR_FIELDS, "intermittent_joint")
    intermittent_rate: float = _default(SENSOR_FIELDS, "intermittent_rate")
    intermittent_steps: int = _default(SENSOR_FIELDS, "intermittent_steps")
    precision_log: bool = _default(SENSOR_FIELDS, "precision_log")
    precision_sigma2: float = _default(SENSOR_FIELDS, "precision_sigma2")
    precision_delta0: float = _default(SENSOR_FIELDS, "precision_delta0")
    precision_steps: int = _default(SENSOR_FIELDS, "precision_steps")

    @property
    def drifts(self) -> bool:
        return self.drift_joint is not None and self.drift_rate != 0

    @property
    def intermittent(self) -> bool:
        return self.intermittent_joint is not None and self.intermittent_rate > 0

    @property
    def ideal(self) -> bool:
        return (self.noise_std == 0 and self.dropout == 0 and self.stuck_joint is None and not self.drifts
                and not self.intermittent)


# The value sections of a task (and of ``--set SECTION.KEY=VALUE``), by name.
SECTIONS: dict[str, type[Section]] = {cls.NAME: cls for cls in (RegulationParams, InferenceParams, HumanParams,
                                                                ControllerParams, SensorParams)}
OPTIONAL_SECTIONS = ("controller", "sensor")

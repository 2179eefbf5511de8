"""Unreliable joint sensors (docs/method.md, section 8: does the regulator tell a faulty sensor
from a surprising world?). The fault acts between the simulated joints and the network:
the log keeps both the true angles (``q_true``) and what the network saw (``q_obs``).

Options (a task file's ``[sensor]`` section or ``--set sensor.KEY=VALUE``:
``torobo_sim.params.SensorParams``), all off by default:

- ``noise_std``: white Gaussian noise on every reading (rad);
- ``dropout``: probability that a reading is lost and the previous one is repeated;
- ``stuck_joint``: index 0-3 (``OBSERVED_JOINTS`` order) of a joint whose reading freezes
  from step ``stuck_from`` on;
- ``drift_joint``, ``drift_rate``, ``drift_from``: a slow bias drift, ``bias_drift``;
- ``intermittent_joint``, ``intermittent_rate``, ``intermittent_steps``: an intermittent
  failure (a loose connector): at each step that joint's reading, while it works, fails with
  probability ``intermittent_rate``; it then freezes at its last value for
  ``intermittent_steps`` steps and works again.

The faults apply in this order: noise, dropout, stuck, drift, intermittent. Each draws from the
one seeded generator only when it is on, so adding a fault leaves the others' draws as they were.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.params import SensorParams
from torobo_sim.robot.model import NETWORK_DT


def bias_drift(t: int, rate: float, start: int, dt: float = NETWORK_DT) -> float:
    """The drifting bias of a reading at network step t (rad):

        b(t) = rate * max(0, t - start) * dt

    a slope of ``rate`` rad/s from step ``start`` on (a sensor whose offset creeps)."""
    return rate * max(0, t - start) * dt


class JointSensors:
    """Seeded fault model: ``read(q_true, t) -> q_measured`` (rad, 4)."""

    def __init__(self, seed: int, params: SensorParams):
        if not isinstance(params, SensorParams):
            raise TypeError(f"JointSensors: params must be SensorParams, got {type(params).__name__}")
        self.params = params
        self.noise_std, self.dropout = params.noise_std, params.dropout
        self.stuck_joint, self.stuck_from = params.stuck_joint, params.stuck_from
        self._rng = np.random.default_rng(seed)
        self._last = None
        self._stuck_value = None
        self._failed_until = -1      # intermittent failure: the reading is frozen while t < this
        self._frozen_value = None

    @property
    def ideal(self) -> bool:
        return self.params.ideal

    def read(self, q_true: np.ndarray, t: int) -> np.ndarray:
        q = np.array(q_true, dtype=float)
        if self.ideal:
            return q
        if self.noise_std > 0:
            q += self.noise_std * self._rng.standard_normal(4)
        if self.dropout > 0 and self._last is not None and self._rng.random() < self.dropout:
            q = self._last.copy()
        if self.stuck_joint is not None and t >= self.stuck_from:
            if self._stuck_value is None:
                self._stuck_value = q[self.stuck_joint]
            q[self.stuck_joint] = self._stuck_value
        p = self.params
        if p.drifts:
            q[p.drift_joint] += bias_drift(t, p.drift_rate, p.drift_from)
        if p.intermittent:
            j = p.intermittent_joint
            if t >= self._failed_until and self._rng.random() < p.intermittent_rate:
                self._failed_until = t + p.intermittent_steps
                self._frozen_value = self._last[j] if self._last is not None else q[j]
            if t < self._failed_until:
                q[j] = self._frozen_value
        self._last = q
        return q

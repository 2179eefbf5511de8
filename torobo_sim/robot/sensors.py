"""Unreliable joint sensors (docs/method.md, section 8: does the regulator tell a faulty sensor
from a surprising world?). The fault acts between the simulated joints and the network:
the log keeps both the true angles (``q_true``) and what the network saw (``q_obs``).

Options (a task file's ``[sensor]`` section or ``--set sensor.KEY=VALUE``:
``torobo_sim.params.SensorParams``), all off by default:

- ``noise_std``: white Gaussian noise on every reading (rad);
- ``dropout``: probability that a reading is lost and the previous one is repeated;
- ``stuck_joint``: index 0-3 (``OBSERVED_JOINTS`` order) of a joint whose reading freezes
  from step ``stuck_from`` on.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.params import SensorParams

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
        self._last = q
        return q

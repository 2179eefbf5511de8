"""One completed step as the log's observers see it: row t of the log (``StepFrame.record``)
and what the loop logs of step t besides its row (``StepState``). The loop builds them
(``live.sink.capture``, ``live.sink.StepObservers``); the log's own Foxglove channels
(``logs.log_scene``) and the live sinks read them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepState:
    """What the loop logs of network step t besides its row: ``d_l1``, ``d_l2`` the latent
    states; ``link_names``, ``link_pos`` (n, 3), ``link_quat`` (n, 4, wxyz) the link poses in
    the world; ``joint_pos``, ``joint_vel``, ``joint_effort``: all 16 joints (rad, rad/s, N*m;
    ``robot.joints.ALL_JOINTS`` order), all at the observation of step t."""

    d_l1: np.ndarray
    d_l2: np.ndarray
    link_names: list
    link_pos: np.ndarray
    link_quat: np.ndarray
    joint_pos: np.ndarray
    joint_vel: np.ndarray
    joint_effort: np.ndarray


@dataclass(frozen=True)
class StepFrame:
    """Row t of the log (``record``: StepRecord field -> value, as written) and its state."""

    record: dict
    state: StepState

    @property
    def step(self) -> int:
        return int(self.record["step"])

    @property
    def time(self) -> float:
        return float(self.record["time"])

    @property
    def w(self) -> float:
        return float(self.record["w"])

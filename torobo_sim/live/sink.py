"""The interface between a loop (``runner.closed_loop``, ``runner.interact``) and whatever
watches it step by step.

A sink has three methods:

- ``open(writer, metadata, geometry)``: once, before the first step, with the run's
  ``RunLogWriter``, its ``run`` metadata (dict) and the geometry table (list of geoms);
- ``step(frame)``: once per network step, when the step's log row is complete, with a
  ``StepFrame``;
- ``close()``: once at the end (also after a failure); must not raise.

The loop calls ``capture(res, sim)`` at step t (latent states, link poses and joints, as it
logs them) and ``StepObservers.step(row, state)`` once row t is written (at t + 1: the row
holds the consequences of step t and ``pred_error``). ``StepObservers`` holds the log's
Foxglove scene (always first) and the live sinks.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Protocol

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


def joint_state(sim):
    """(angles, velocities, motor torques) of all 16 joints of a ``Simulation``: the scene has
    exactly the robot's 16 hinges, in ALL_JOINTS order (``robot.model.load_model`` checks it),
    and actuator i drives dof i (the controller checks it)."""
    d = sim.physics.data
    return np.array(d.qpos), np.array(d.qvel), np.array(d.ctrl)


def capture(res, sim) -> StepState:
    """Step t's state: ``res`` the ER result, ``sim`` the Simulation before it steps."""
    names, pos, quat = sim.link_poses()
    q, qd, tau = joint_state(sim)
    return StepState(d_l1=np.asarray(res.d_l1), d_l2=np.asarray(res.d_l2), link_names=list(names), link_pos=pos,
                     link_quat=quat, joint_pos=q, joint_vel=qd, joint_effort=tau)


class Sink(Protocol):
    def open(self, writer, metadata: dict, geometry: list[dict]) -> None: ...

    def step(self, frame: StepFrame) -> None: ...

    def close(self) -> None: ...


def regime_split(regulation: dict) -> float:
    """The w that splits the regimes of a run with these ``[regulation]`` settings:
    sqrt(w_H w_L) (``pvrnn.regulator.regime_threshold``); w >= it is 'high', else 'low'."""
    from torobo_sim.pvrnn.regulator import RegulationParams, regime_threshold

    return regime_threshold(RegulationParams(**regulation))


def regime(w: float, split: float) -> str:
    return "high" if w >= split else "low"


class StepObservers:
    """The log's Foxglove scene and the live sinks, opened at once; ``step(row, state)`` gives
    each the frame of a completed row, ``close`` closes each (a failing close is reported,
    not raised)."""

    def __init__(self, writer, metadata: dict, geometry: list[dict], live=()):
        from torobo_sim.live.log_scene import LogScene

        self.sinks = []
        for sink in [LogScene(), *(live or ())]:
            self.sinks.append(sink)  # appended first, so a failed open is still closed
            sink.open(writer, metadata, geometry)

    def step(self, record: dict, state: StepState) -> None:
        frame = StepFrame(record=record, state=state)
        for sink in self.sinks:
            sink.step(frame)

    def close(self) -> None:
        for sink in reversed(self.sinks):
            try:
                sink.close()
            except Exception as e:  # noqa: BLE001 - closing one viewer must not lose the log
                print(f"warning: closing {type(sink).__name__} failed: {e}", file=sys.stderr)
        self.sinks = []

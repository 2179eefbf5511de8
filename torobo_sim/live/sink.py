"""The interface between a loop (``runner.closed_loop``, ``runner.interact``) and whatever
watches it step by step.

A sink has three methods:

- ``open(writer, metadata, geometry)``: once, before the first step, with the run's
  ``RunLogWriter``, its ``run`` metadata (dict) and the geometry table (list of geoms);
- ``step(frame)``: once per network step, when the step's log row is complete, with a
  ``logs.frame.StepFrame``;
- ``close()``: once at the end (also after a failure); must not raise.

The loop calls ``capture(res, sim)`` at step t (latent states, link poses and joints, as it
logs them) and ``StepObservers.step(row, state)`` once row t is written (at t + 1: the row
holds the consequences of step t and ``pred_error``). ``StepObservers`` holds the log's
Foxglove scene (``logs.log_scene.LogScene``, always first) and the live sinks.
"""

from __future__ import annotations

import sys
from typing import Protocol

import numpy as np

from torobo_sim.logs.frame import StepFrame, StepState
from torobo_sim.logs.log_scene import LogScene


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


class StepObservers:
    """The log's Foxglove scene and the live sinks, opened at once; ``step(row, state)`` gives
    each the frame of a completed row, ``close`` closes each (a failing close is reported,
    not raised)."""

    def __init__(self, writer, metadata: dict, geometry: list[dict], live=()):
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

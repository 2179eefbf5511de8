"""The run log's Foxglove-native channels, written step by step: the robot's geometry as a
SceneUpdate on the ``/tf`` frames (once, at the first step), the human's force as arrows
coloured by regime (``torobo_sim.regime``), and all 16 joints
(``RunLogWriter.write_robot_scene``, ``write_human_force``, ``write_joint_states``). Each is
written when its row is complete, with the row's time: the arrows show the force of the row
(over the env step that executed its target) at the wrists' positions at its observation."""

from __future__ import annotations

import numpy as np

from torobo_sim import regime
from torobo_sim.logs.frame import StepFrame
from torobo_sim.robot.joints import ALL_JOINTS


class LogScene:
    """An observer that writes into the run's own log (always the first observer, before
    any live sink: ``live.sink.StepObservers``)."""

    def open(self, writer, metadata: dict, geometry: list[dict]) -> None:
        self.writer, self.geometry = writer, geometry
        self.w_high, self.w_low = regime.bounds(metadata["regulation"])
        self._scene_written = False

    def step(self, frame: StepFrame) -> None:
        r = frame.record
        if not self._scene_written:
            self.writer.write_robot_scene(self.geometry, frame.time)
            self._scene_written = True
        self.writer.write_human_force(frame.step, frame.time, np.reshape(r["hand_pos"], (2, 3)),
                                      np.reshape(r["human_force_vec"], (2, 3)),
                                      regime.name_of(frame.w, self.w_high, self.w_low))
        st = frame.state
        self.writer.write_joint_states(frame.step, frame.time, ALL_JOINTS, st.joint_pos, st.joint_vel, st.joint_effort)

    def close(self) -> None:
        pass

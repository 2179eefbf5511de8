"""Writing one run's MCAP log: protobuf schemas embedded, written to ``PATH.partial`` and
renamed into place when finished (fsynced, then the folder fsynced: ``fileio.sync_file`` and
``fileio.commit``), so an existing log is never half-overwritten."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from mcap_protobuf.writer import Writer

from torobo_sim.fileio import check_output_path, commit, sync_file
from torobo_sim.logs import scene, schema


def _ns(t: float) -> int:
    return int(round(t * 1e9))


class RunLogWriter:
    """One run's log. ``close()`` finishes the file (index, footer) and moves it into place;
    ``discard()`` removes the partial file instead."""

    def __init__(self, path, metadata: dict, force: bool = False):
        self.path = check_output_path(path, force)
        self._partial = self.path.with_name(self.path.name + ".partial")
        self._file = open(self._partial, "wb")
        self._writer = Writer(self._file)
        self._writer.add_metadata(schema.RUN_METADATA, {k: _as_text(v) for k, v in metadata.items()})
        self.steps_written = 0

    def write_step(self, record: dict) -> None:
        """One network step: ``record`` maps StepRecord field names to values."""
        msg = schema.StepRecord()
        for name, value in record.items():
            if name in schema.VECTOR_FIELDS:
                getattr(msg, name).extend(np.asarray(value, dtype=float).ravel().tolist())
            else:
                setattr(msg, name, value)
        self._writer.write_message(schema.STEP_TOPIC, msg, log_time=_ns(record["time"]),
                                   publish_time=_ns(record["time"]), sequence=record["step"])
        self.steps_written += 1

    def write_states(self, step: int, time: float, w: float, d_l1, d_l2) -> None:
        msg = schema.LatentStates(step=step, w=w)
        msg.d_l1.extend(np.asarray(d_l1, dtype=float).tolist())
        msg.d_l2.extend(np.asarray(d_l2, dtype=float).tolist())
        self._writer.write_message(schema.STATES_TOPIC, msg, log_time=_ns(time), publish_time=_ns(time), sequence=step)

    def write_transforms(self, step: int, time: float, names, pos, quat) -> None:
        """Every link's pose in ``world`` (foxglove.FrameTransforms); quat is wxyz."""
        msg = FrameTransforms()
        sec, nsec = divmod(_ns(time), 1_000_000_000)
        for name, p, q in zip(names, np.asarray(pos, float), np.asarray(quat, float)):
            tf = FrameTransform(parent_frame_id="world", child_frame_id=name)
            tf.timestamp.seconds, tf.timestamp.nanos = int(sec), int(nsec)
            tf.translation.x, tf.translation.y, tf.translation.z = p.tolist()
            tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = q.tolist()
            msg.transforms.append(tf)
        self._writer.write_message(schema.TF_TOPIC, msg, log_time=_ns(time), publish_time=_ns(time), sequence=step)

    # --- Foxglove-native channels (logs/scene.py builds the messages) --------------------
    def write_robot_scene(self, geoms: list[dict], time: float = 0.0) -> None:
        """The robot's geoms as ``foxglove.SceneUpdate`` entities on the ``/tf`` frames (once)."""
        self._writer.write_message(schema.ROBOT_SCENE_TOPIC, scene.robot_scene(geoms, time),
                                   log_time=_ns(time), publish_time=_ns(time), sequence=0)

    def write_human_force(self, step: int, time: float, hand_pos, force_vec, regime: str) -> None:
        """The human's force at each wrist as arrows coloured by ``regime`` ('high'/'low')."""
        self._writer.write_message(schema.HUMAN_FORCE_TOPIC, scene.force_arrows(hand_pos, force_vec, regime, time),
                                   log_time=_ns(time), publish_time=_ns(time), sequence=step)

    def write_joint_states(self, step: int, time: float, names, position, velocity=None, effort=None) -> None:
        """All joints (``foxglove.JointStates``): angle, velocity, motor torque."""
        self._writer.write_message(schema.JOINTS_TOPIC, scene.joint_states(names, time, position, velocity, effort),
                                   log_time=_ns(time), publish_time=_ns(time), sequence=step)

    def add_tap(self, tap) -> None:
        """Also hand every message written from now on to ``tap(topic, message, log_time_ns)``
        (a live stream of the log's own channels)."""
        self._writer = _Tee(self._writer, tap)

    def add_metadata(self, name: str, data: dict) -> None:
        self._writer.add_metadata(name, {k: _as_text(v) for k, v in data.items()})

    def close(self) -> Path:
        """Finish the MCAP, fsync it and move it to its final path."""
        if self._file.closed:
            return self.path
        self._writer.finish()
        sync_file(self._file)
        self._file.close()
        commit(self._partial, self.path)
        return self.path

    def discard(self) -> None:
        """Abandon the log: no partial output is left behind."""
        if not self._file.closed:
            self._file.close()
        self._partial.unlink(missing_ok=True)


class _Tee:
    """An mcap-protobuf writer that passes each message on to a tap after writing it."""

    def __init__(self, inner, tap):
        self._inner, self._tap = inner, tap

    def write_message(self, topic, message, log_time=None, publish_time=None, sequence=0):
        self._inner.write_message(topic, message, log_time=log_time, publish_time=publish_time, sequence=sequence)
        self._tap(topic, message, log_time)

    def __getattr__(self, name):  # add_metadata, finish, ...
        return getattr(self._inner, name)


def _as_text(v) -> str:
    return v if isinstance(v, str) else json.dumps(v, sort_keys=True)

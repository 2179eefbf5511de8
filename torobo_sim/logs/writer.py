"""Writing one run's MCAP log: protobuf schemas embedded, written to a temp name of its own,
``PATH.<token>.partial``, under the output's exclusive lock (``fileio.output_lock``), and
renamed into place when finished (fsynced, then the folder fsynced: ``fileio.sync_file`` and
``fileio.commit``), so an existing log is never half-overwritten and two writers never share
a file.

Crash safety: the writer ends the MCAP chunk in progress and fsyncs the file every
``chunk_steps`` step rows (default ``CHUNK_STEPS``, one second of the run at 10 Hz), so a
SIGKILL or a power loss loses at most the last chunk's steps; ``torobo-sim recover`` turns
such a ``.partial`` into a valid log (``logs.recover``). The ``run`` metadata carries
``metadata_sha256``, a checksum of its own content (``schema.metadata_checksum``), checked
on read. A second record, ``provenance`` (``logs.provenance``), names the code that made the
log and when; every message's log/publish time and header stamp is the simulated time offset
by its ``time_offset_ns`` (the creation time), so a viewer shows a real date; the readers
subtract it again (``logs.reader``).

An interrupted run never replaces a finished log: when the ``interrupted`` record has been
written (``add_metadata(schema.INTERRUPTED_METADATA, ...)``) and a file already stands at the
final path (a run under ``force``), ``close()`` finishes the log beside it as
``NAME.interrupted.mcap`` (``interrupted_path``; an older interrupted log there is replaced)
and says so on stderr; the old result is left as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import sys
from pathlib import Path

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from mcap_protobuf.writer import Writer

from torobo_sim.errors import OutputExists
from torobo_sim.fileio import check_output_path, commit, disk_errors, output_lock, sync_file
from torobo_sim.logs import scene, schema
from torobo_sim.logs.provenance import provenance_record

# Step rows per chunk: the writer closes a chunk (and fsyncs) at least this often. 10 rows are
# one second of a run at the network's 10 Hz, and a few tenths of a second of wall time.
CHUNK_STEPS = 10




class RunLogWriter:
    """One run's log. ``close()`` finishes the file (index, footer) and moves it into place;
    ``discard()`` removes the partial file instead. A full disk at any write is a one-line
    UserError (``fileio.disk_errors``) after which the partial file is gone."""

    def __init__(self, path, metadata: dict, force: bool = False, chunk_steps: int = CHUNK_STEPS,
                 provenance: dict | None = None):
        """``metadata``: the ``run`` record (``logs.metadata.run_record``), written as given;
        ``provenance``: the ``provenance`` record (default: ``provenance.provenance_record()``,
        made now), whose ``time_offset_ns`` every message time and stamp is offset by."""
        self.provenance = dict(provenance if provenance is not None else provenance_record())
        self.time_offset_ns = int(self.provenance["time_offset_ns"])
        self.path = check_output_path(path, force)
        self.final_path = self.path      # where close() put the log (``interrupted_path`` beside an old one)
        self.interrupted = False
        self.chunk_steps = int(chunk_steps)
        self._lock = output_lock(self.path).acquire()
        self._file = None
        try:
            if self.path.exists() and not force:  # finished by another writer since the check
                raise OutputExists(f"{self.path}: output file exists")
            self._partial, self._file = _open_partial(self.path)
            with self._guard():
                self._writer = Writer(self._file)
                self._writer.add_metadata(schema.RUN_METADATA, schema.seal_metadata(
                    {k: _as_text(v) for k, v in metadata.items()}))
                self._writer.add_metadata(schema.PROVENANCE_METADATA, {k: _as_text(v) for k, v in self.provenance.items()})
        except BaseException:
            self.discard()
            raise
        self.steps_written = 0

    def _ns(self, t: float) -> int:
        """A message's log/publish time: simulated seconds, offset to the creation time."""
        return scene.stamp_ns(t, self.time_offset_ns)

    @property
    def partial_path(self) -> Path:
        """The file being written (``PATH.<token>.partial``)."""
        return self._partial

    @contextlib.contextmanager
    def _guard(self):
        """A full disk: discard the partial file and raise one line naming the log."""
        try:
            with disk_errors(self.path):
                yield
        except BaseException:
            self.discard()
            raise

    def flush(self) -> None:
        """End the chunk in progress and fsync: every step row written so far survives a kill."""
        with self._guard():
            self._writer._writer.flush()  # mcap_protobuf.Writer's mcap.writer.Writer: ends the chunk
            sync_file(self._file)

    def write_step(self, record: dict) -> None:
        """One network step: ``record`` maps StepRecord field names to values. Every
        ``chunk_steps`` rows the chunk so far is closed and fsynced first (``flush``)."""
        if self.steps_written and self.steps_written % self.chunk_steps == 0:
            self.flush()
        msg = schema.StepRecord()
        for name, value in record.items():
            if name in schema.VECTOR_FIELDS:
                getattr(msg, name).extend(np.asarray(value, dtype=float).ravel().tolist())
            else:
                setattr(msg, name, value)
        with self._guard():
            self._writer.write_message(schema.STEP_TOPIC, msg, log_time=self._ns(record["time"]),
                                       publish_time=self._ns(record["time"]), sequence=record["step"])
        self.steps_written += 1

    def write_states(self, step: int, time: float, w: float, d_l1, d_l2) -> None:
        msg = schema.LatentStates(step=step, w=w)
        msg.d_l1.extend(np.asarray(d_l1, dtype=float).tolist())
        msg.d_l2.extend(np.asarray(d_l2, dtype=float).tolist())
        self._write(schema.STATES_TOPIC, msg, log_time=self._ns(time), publish_time=self._ns(time), sequence=step)

    def write_message(self, topic: str, message, step: int, time: float) -> None:
        """One message of an optional channel (``schema``'s precision or adaptation messages)
        at step ``step``, simulated time ``time`` (s; offset to the creation time like every
        channel's)."""
        self._write(topic, message, log_time=self._ns(time), publish_time=self._ns(time), sequence=step)

    def write_transforms(self, step: int, time: float, names, pos, quat) -> None:
        """Every link's pose in ``world`` (foxglove.FrameTransforms); quat is wxyz."""
        msg = FrameTransforms()
        sec, nsec = divmod(self._ns(time), 1_000_000_000)
        sec, nsec = int(sec), int(nsec)
        for name, p, q in zip(names, np.asarray(pos, float).tolist(), np.asarray(quat, float).tolist()):
            tf = msg.transforms.add(parent_frame_id="world", child_frame_id=name)  # built in place, not copied in
            tf.timestamp.seconds, tf.timestamp.nanos = sec, nsec
            tf.translation.x, tf.translation.y, tf.translation.z = p
            tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = q
        self._write(schema.TF_TOPIC, msg, log_time=self._ns(time), publish_time=self._ns(time), sequence=step)

    # --- Foxglove-native channels (logs/scene.py builds the messages) --------------------
    def write_robot_scene(self, geoms: list[dict], time: float = 0.0) -> None:
        """The robot's geoms as ``foxglove.SceneUpdate`` entities on the ``/tf`` frames (once)."""
        self._write(schema.ROBOT_SCENE_TOPIC, scene.robot_scene(geoms, time, self.time_offset_ns),
                                   log_time=self._ns(time), publish_time=self._ns(time), sequence=0)

    def write_human_force(self, step: int, time: float, hand_pos, force_vec, regime: str) -> None:
        """The human's force at each wrist as arrows coloured by ``regime`` ('high'/'low')."""
        self._write(schema.HUMAN_FORCE_TOPIC, scene.force_arrows(hand_pos, force_vec, regime, time, self.time_offset_ns),
                                   log_time=self._ns(time), publish_time=self._ns(time), sequence=step)

    def write_joint_states(self, step: int, time: float, names, position, velocity=None, effort=None) -> None:
        """All joints (``foxglove.JointStates``): angle, velocity, motor torque."""
        self._write(schema.JOINTS_TOPIC, scene.joint_states(names, time, position, velocity, effort, self.time_offset_ns),
                                   log_time=self._ns(time), publish_time=self._ns(time), sequence=step)

    def _write(self, topic, message, **times) -> None:
        with self._guard():
            self._writer.write_message(topic, message, **times)

    def add_tap(self, tap) -> None:
        """Also hand every message written from now on to ``tap(topic, message, log_time_ns)``
        (a live stream of the log's own channels)."""
        self._writer = _Tee(self._writer, tap)

    def add_metadata(self, name: str, data: dict) -> None:
        if name == schema.INTERRUPTED_METADATA:
            self.interrupted = True
        with self._guard():
            self._writer.add_metadata(name, {k: _as_text(v) for k, v in data.items()})

    def close(self) -> Path:
        """Finish the MCAP, fsync it, move it to its final path and release the lock."""
        if self._file is None or self._file.closed:
            return self.final_path
        target = self.path
        if self.interrupted and self.path.exists():  # never an interrupted run over a finished one
            target = interrupted_path(self.path)
        with self._guard():
            self._writer.finish()
            sync_file(self._file)
            self._file.close()
            if target == self.path:
                commit(self._partial, target)
            else:
                with output_lock(target):
                    commit(self._partial, target)
        self._lock.release()
        self.final_path = target
        if target != self.path:
            print(f"{self.path} exists: the interrupted run is kept beside it as {target}", file=sys.stderr)
        return target

    def discard(self) -> None:
        """Abandon the log: no partial output is left behind, and the lock is released."""
        if self._file is not None:
            with contextlib.suppress(OSError):  # a full disk may refuse the buffered bytes
                self._file.close()
            self._partial.unlink(missing_ok=True)
        self._lock.release()


def interrupted_path(path) -> Path:
    """``NAME.mcap`` -> ``NAME.interrupted.mcap``: where an interrupted run goes when a log
    already stands at its path."""
    path = Path(path)
    return path.with_name(f"{path.stem}.interrupted{path.suffix}")


def _open_partial(path: Path):
    """A new file ``PATH.<token>.partial`` of this writer's own (created exclusively)."""
    while True:
        partial = path.with_name(f"{path.name}.{secrets.token_hex(4)}.partial")
        try:
            fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        return partial, os.fdopen(fd, "wb")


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

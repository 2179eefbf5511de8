"""Reading a run's MCAP log back into numpy columns (mcap + the file's own protobuf schemas).

Used by analysis and replay; imports neither torch nor mujoco.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from torobo_sim.errors import UserError
from torobo_sim.logs import schema
from torobo_sim.logs.provenance import time_offset_ns

@dataclass
class RunLog:
    """One run: ``metadata`` (record name -> dict), ``steps`` (field -> array, one row per
    step), ``states`` (d_l1, d_l2, step, w arrays; empty if not logged)."""

    path: Path
    metadata: dict
    steps: dict
    states: dict = field(default_factory=dict)

    @property
    def run(self) -> dict:
        """The ``run`` metadata with JSON values decoded."""
        return decode_record(self.metadata.get(schema.RUN_METADATA, {}))

    def __len__(self) -> int:
        return len(self.steps["step"])

    def to_arrow(self):
        """The per-step channel as a pyarrow Table, one row per step, the run record (JSON
        text) in the schema's metadata (``logs.table.steps_table``)."""
        from torobo_sim.logs.table import steps_table

        return steps_table(self.steps, {k: str(v) for k, v in self.metadata.get(schema.RUN_METADATA, {}).items()})

    def to_pandas(self):
        """The per-step channel as a pandas DataFrame (``logs.table.steps_dataframe``); one
        UserError line where pandas is not installed."""
        from torobo_sim.logs.table import steps_dataframe

        return steps_dataframe(self.steps, self.path)


def logged_geoms(metadata: dict) -> list[dict]:
    """The list of geoms of a log (``geometry`` record, key ``geoms``); [] if absent."""
    rec = metadata.get(schema.GEOMETRY_METADATA)
    if not rec:
        return []
    raw = rec.get("geoms", next(iter(rec.values())))
    geoms = json.loads(raw) if isinstance(raw, str) else raw
    return [g for g in geoms if isinstance(g, dict) and "body" in g]


def decode_record(record: dict) -> dict:
    """A metadata record with its JSON values decoded (plain text kept as it is)."""
    out = {}
    for k, v in record.items():
        try:
            out[k] = json.loads(v)
        except (json.JSONDecodeError, TypeError):
            out[k] = v
    return out


def _columns(messages, fields) -> dict:
    cols = {}
    for name in fields:
        values = [getattr(m, name) for m in messages]
        if name in schema.VECTOR_FIELDS:
            cols[name] = np.array([list(v) for v in values], dtype=float)
        elif values and isinstance(values[0], str):
            cols[name] = np.array(values, dtype=str)
        else:
            cols[name] = np.array(values)
    return cols


def iter_topic(path, topics):
    """Decoded (topic, message) pairs of ``topics`` from ``path`` (chunk CRCs checked).

    Any failure of the reading stack on a corrupt, truncated or foreign file (mcap's own
    errors, struct, zstd, protobuf decoding) becomes one UserError naming the file; the try
    covers only the library's reading, not the caller's use of the messages. A file whose
    summary lists its channels, none of them on ``topics``, yields nothing without reading its
    chunks (a run that did not log a channel)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            if summary is not None and summary.channels and not any(
                    c.topic in topics for c in summary.channels.values()):
                return
            for _schema, channel, _msg, decoded in reader.iter_decoded_messages(topics=topics):
                yield channel.topic, decoded
    except FileNotFoundError:
        raise UserError(f"{path}: no such log file") from None
    except Exception as e:  # noqa: BLE001 - whatever mcap/zstd/protobuf raise on a damaged file
        raise UserError(f"{path}: not a readable MCAP log ({type(e).__name__}: {str(e)[:120]})") from None


def read_run(path, states: bool = True) -> RunLog:
    """Read the per-step channel (and the latent states) of one log.

    Raises UserError naming the file for a missing, corrupt, truncated or foreign file, and
    naming the field for a log whose step schema lacks a required field.
    """
    path = Path(path)
    topics = [schema.STEP_TOPIC] + ([schema.STATES_TOPIC] if states else [])
    steps, latents = [], []
    for topic, msg in iter_topic(path, topics):
        (steps if topic == schema.STEP_TOPIC else latents).append(msg)
    if not steps:
        raise UserError(f"{path}: not a torobo_sim run log (no messages on {schema.STEP_TOPIC})")
    present = {f.name for f in steps[0].DESCRIPTOR.fields}
    for name in schema.REQUIRED_STEP_FIELDS:
        if name not in present:
            raise UserError(f"{path}: log is missing the field {name!r} on {schema.STEP_TOPIC}")
    metadata = read_metadata(path)
    cols = _columns(steps, [n for n in schema.STEP_FIELD_NAMES if n in present])
    lat = _columns(latents, [f[0] for f in schema.STATES_FIELDS]) if latents else {}
    return RunLog(path=path, metadata=metadata, steps=cols, states=lat)


def read_precision(path) -> dict | None:
    """A run's sensory-precision estimate (``/torobo/precision``, ``schema.PRECISION_FIELDS``) as
    columns: ``step`` (n,) and, per observed joint, ``innovation``, ``torque_deviation``,
    ``explained``, ``unexplained``, ``precision`` (n, 4); None for a log without it (the estimate
    was off in that run)."""
    msgs = [m for _t, m in iter_topic(path, [schema.PRECISION_TOPIC])]
    if not msgs:
        return None
    cols = {"step": np.array([m.step for m in msgs], dtype=np.int64)}
    for name, *_ in schema.PRECISION_FIELDS[1:]:
        cols[name] = np.array([list(getattr(m, name)) for m in msgs], dtype=float)
    return cols


def read_metadata(path) -> dict:
    """The log's metadata records (name -> dict of text), the ``run`` record's checksum
    checked (``schema.metadata_checksum``; a log written before checksums has none)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    except FileNotFoundError:
        raise UserError(f"{path}: no such log file") from None
    except Exception as e:  # noqa: BLE001 - as in iter_topic
        raise UserError(f"{path}: unreadable MCAP metadata ({type(e).__name__})") from None
    run = metadata.get(schema.RUN_METADATA, {})
    if schema.METADATA_CHECKSUM in run and schema.metadata_checksum(run) != run[schema.METADATA_CHECKSUM]:
        raise UserError(f"{path}: run metadata fails its checksum ({schema.METADATA_CHECKSUM}): "
                        "the record was altered or damaged")
    return metadata


def stamp_time(timestamp, offset_ns: int) -> float:
    """The simulated time (s) of a header stamp: the log's offset (``provenance``
    ``time_offset_ns``) taken off in integer ns, then the ns as seconds (one correctly rounded
    division: the simulated time the writer got, to the nanosecond)."""
    return (timestamp.seconds * 1_000_000_000 + timestamp.nanos - offset_ns) / 1e9


def read_transforms(path):
    """Link poses per step: (names, times (T,), pos (T, n, 3), quat wxyz (T, n, 4)); times
    on the simulated clock (``stamp_time``)."""
    names, times, pos, quat = None, [], [], []
    offset = time_offset_ns(read_metadata(path))
    for _topic, msg in iter_topic(path, [schema.TF_TOPIC]):
        if names is None:
            names = [t.child_frame_id for t in msg.transforms]
        times.append(stamp_time(msg.transforms[0].timestamp, offset))
        pos.append([(t.translation.x, t.translation.y, t.translation.z) for t in msg.transforms])
        quat.append([(t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z) for t in msg.transforms])
    if names is None:
        raise UserError(f"{Path(path)}: log has no link transforms on {schema.TF_TOPIC}")
    return names, np.array(times), np.array(pos), np.array(quat)


def read_joint_states(path):
    """All joints per step (``/torobo/joints``, foxglove.JointStates): (names, times (T,),
    angles (T, n) rad; times on the simulated clock); UserError naming the file if the log has none."""
    names, times, angles = None, [], []
    offset = time_offset_ns(read_metadata(path))
    for _topic, msg in iter_topic(path, [schema.JOINTS_TOPIC]):
        if names is None:
            names = [j.name for j in msg.joints]
        times.append(stamp_time(msg.timestamp, offset))
        angles.append([j.position for j in msg.joints])
    if names is None:
        raise UserError(f"{Path(path)}: log has no joint states on {schema.JOINTS_TOPIC}")
    return names, np.array(times), np.array(angles)


def collect_log_paths(items) -> list[Path]:
    """Log files named by ``items``: files as given, folders searched recursively for
    ``*.mcap``. UserError for a missing path or a folder without logs."""
    found = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            logs = sorted(p.rglob("*.mcap"))
            if not logs:
                raise UserError(f"{p}: folder holds no .mcap logs")
            found += logs
        elif p.is_file():
            found.append(p)
        else:
            raise UserError(f"{p}: no such log file or folder")
    seen, unique = set(), []
    for p in found:
        r = p.resolve()
        if r not in seen:
            seen.add(r)
            unique.append(p)
    return unique

"""Rebuilding a valid log from a killed run's ``PATH.<token>.partial`` file.

The writer ends a chunk every ``writer.CHUNK_STEPS`` step rows, so a partial file is a valid
MCAP prefix: header, metadata, complete chunks, then perhaps one chunk cut short. ``recover``
reads the records in order with the mcap library's stream reader (CRCs checked), keeps every
record up to the first damaged or truncated one (a chunk is kept whole or not at all), and
writes them to a new MCAP with its index and footer, plus a ``recovered`` metadata record
holding the step count. No MCAP parsing of our own.

Only this project's logs are recovered: a partial whose records hold no ``run`` metadata
record (another program's MCAP named ``.partial``) is refused, as is an
output path equal to the partial itself, and a message on a channel the file never
registered (a damaged or forged file) ends the recovery with one line, nothing written.
"""

from __future__ import annotations

import re
from pathlib import Path

from mcap.reader import breakup_chunk
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import Writer

from torobo_sim.errors import UserError
from torobo_sim.fileio import atomic_write, check_output_path, clear_stale_lock, lock_holder, refuse_same
from torobo_sim.logs import schema

_TOKEN = re.compile(r"^(?P<log>.+)\.[0-9a-f]{8}\.partial$")


def default_output(partial: Path) -> Path:
    """``RUN.mcap.<token>.partial`` (or ``RUN.mcap.partial``) -> ``RUN.mcap``."""
    m = _TOKEN.match(partial.name)
    return partial.with_name(m.group("log") if m else partial.name.removesuffix(".partial"))


def read_complete_records(path: Path):
    """(header, records, stop): the records of ``path`` in file order up to the first
    damaged one, chunks expanded into their records; ``stop`` says why reading ended."""
    header, records = None, []
    stop = "end of file inside a record (the run was killed)"
    with open(path, "rb") as f:
        stream = StreamReader(f, emit_chunks=True, validate_crcs=True).records
        while True:
            try:
                rec = next(stream)
                inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) else [rec]
            except StopIteration:
                break
            except Exception as e:  # noqa: BLE001 - any failure of the library marks the first damaged record
                if not str(e) and type(e).__name__ in ("EndOfFile", "EOFError"):
                    break
                stop = f"damaged record ({type(e).__name__}: {str(e)[:80]})" if str(e) else stop
                break
            if isinstance(rec, Header):
                header = rec
            elif isinstance(rec, (DataEnd, Footer)):
                stop = "complete file"
                break
            records += [r for r in inner if isinstance(r, (Schema, Channel, Message, Metadata))]
    if header is None:
        raise UserError(f"{path}: not an MCAP file (no header)")
    return header, records, stop


def check_own_log(path: Path, records) -> None:
    """UserError unless the records are this project's log: a ``run`` metadata record (with
    its ``log_schema`` or its checksum), and every message on a channel registered before it."""
    runs = [r for r in records if isinstance(r, Metadata) and r.name == schema.RUN_METADATA]
    if not runs or not {"log_schema", schema.METADATA_CHECKSUM} & set(runs[0].metadata):
        raise UserError(f"{path}: not a torobo_sim run log (no '{schema.RUN_METADATA}' metadata record); "
                        "nothing recovered")
    registered, schemas = set(), {0}
    for r in records:
        if isinstance(r, Schema):
            schemas.add(r.id)
        elif isinstance(r, Channel):
            if r.schema_id not in schemas:
                raise UserError(f"{path}: channel {r.id} ({r.topic[:40]}) names schema {r.schema_id}, never registered; "
                                "nothing recovered")
            registered.add(r.id)
        elif isinstance(r, Message) and r.channel_id not in registered:
            raise UserError(f"{path}: a message on channel {r.channel_id}, never registered (a damaged or forged "
                            "file); nothing recovered")


def recover(partial, out=None, force: bool = False) -> dict:
    """Write the complete chunks of ``partial`` as a valid log at ``out`` (default: the
    partial's name without ``.<token>.partial``); returns {'path', 'steps', 'stop'}.
    UserError if the file is still being written, unreadable, or holds no complete step."""
    partial = Path(partial)
    if not partial.is_file():
        raise UserError(f"{partial}: no such partial log")
    if not partial.name.endswith(".partial"):
        raise UserError(f"{partial}: expected a killed run's .partial file")
    out = Path(out) if out is not None else default_output(partial)
    refuse_same(out, partial)
    holder = lock_holder(default_output(partial))
    if holder is not None:
        raise UserError(f"{partial}: still being written ({holder})")
    out = check_output_path(out, force)
    try:
        header, records, stop = read_complete_records(partial)
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - a file that is no MCAP at all
        raise UserError(f"{partial}: not an MCAP file ({type(e).__name__})") from None
    check_own_log(partial, records)
    channels = {r.id: r for r in records if isinstance(r, Channel)}
    step_channels = {i for i, c in channels.items() if c.topic == schema.STEP_TOPIC}
    steps = sum(isinstance(r, Message) and r.channel_id in step_channels for r in records)
    if steps == 0:
        raise UserError(f"{partial}: no complete chunk of step rows to recover ({stop})")
    with atomic_write(out) as f:
        w = Writer(f)
        w.start(profile=header.profile, library=header.library)
        schema_ids, channel_ids = {}, {}
        for r in records:
            if isinstance(r, Schema):
                schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
            elif isinstance(r, Channel):
                channel_ids[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                       schema_ids.get(r.schema_id, 0), dict(r.metadata))
            elif isinstance(r, Message):
                w.add_message(channel_ids[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
            else:
                w.add_metadata(r.name, dict(r.metadata))
        w.add_metadata(schema.RECOVERED_METADATA, {"steps": str(steps), "from": partial.name, "stop": stop})
        w.finish()
    clear_stale_lock(default_output(partial))
    return {"path": out, "steps": steps, "stop": stop}

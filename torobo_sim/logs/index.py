"""A log folder's index, ``DIR/index.parquet`` (pyarrow): one row per run, written by the
sweep and experiment commands (``runner.sweep_index``), read by analysis. The grid's keys
(the --set keys a sweep varies, one column each) are named in the file's schema metadata."""

from __future__ import annotations

import json
from pathlib import Path

from torobo_sim.errors import UserError
from torobo_sim.fileio import atomic_path

INDEX_NAME = "index.parquet"
GRID_KEYS_META = b"torobo_sim.grid_keys"


def index_path(folder) -> Path:
    return Path(folder) / INDEX_NAME


def read_index(folder) -> tuple[list[dict], list[str]]:
    """(rows, grid keys) of the folder's index; ([], []) if it has none or it cannot be read;
    UserError if its grid keys are not a JSON list of names."""
    import pyarrow.parquet as pq

    path = index_path(folder)
    if not path.is_file():
        return [], []
    try:
        table = pq.read_table(path)
    except Exception:  # noqa: BLE001 - a damaged index counts as none (the logs are the record)
        return [], []
    meta = table.schema.metadata or {}
    try:
        keys = json.loads(meta.get(GRID_KEYS_META, b"[]"))
    except (ValueError, UnicodeDecodeError):
        keys = None
    if not isinstance(keys, list) or not all(isinstance(k, str) for k in keys):
        raise UserError(f"{path}: grid keys in the index's metadata are not a JSON list of names "
                        f"({meta.get(GRID_KEYS_META, b'')[:40]!r}); rewrite it with the sweep command")
    return table.to_pylist(), keys


def write_index(folder, columns: dict, grid_keys) -> Path:
    """Write the index (``columns``: name -> pyarrow array, in order) atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(columns).replace_schema_metadata({GRID_KEYS_META: json.dumps(list(grid_keys)).encode()})
    out = index_path(folder)
    with atomic_path(out) as tmp:
        pq.write_table(table, tmp)
    return out

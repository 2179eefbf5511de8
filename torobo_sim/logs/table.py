"""A run's per-step channel as a table: ``steps_table`` (pyarrow) and ``steps_dataframe``
(pandas, where installed). ``RunLog.to_arrow()`` / ``RunLog.to_pandas()`` call them.

One row per network step, one column per step field of the log (``schema.STEP_FIELDS``, in
the log's order): scalars as typed columns with the reader's dtypes (``step``,
``er_iterations`` int64, text as strings, the rest float64; NaN stays NaN), vectors as fixed-size lists of float64 (``q_obs``:
4 per row, ``human_force_vec``: 6, ...). pandas holds a vector column as one numpy array per
row. Imports neither torch nor mujoco.
"""

from __future__ import annotations

import numpy as np

from torobo_sim.errors import UserError


def _arrow_column(values: np.ndarray):
    import pyarrow as pa

    if values.ndim == 2:
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).ravel(), type=pa.float64())
        return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])
    if values.dtype.kind in "US":
        return pa.array(values.astype(str).tolist(), type=pa.string())
    return pa.array(values)  # the reader's dtype: int64 counters, float64 values (NaN kept)


def steps_table(steps: dict, metadata: dict | None = None):
    """The per-step columns ``steps`` (field -> (T,) or (T, n) array) as a pyarrow Table;
    ``metadata`` (text -> text), if given, becomes the schema's metadata."""
    import pyarrow as pa

    table = pa.table({name: _arrow_column(np.asarray(values)) for name, values in steps.items()})
    return table.replace_schema_metadata(metadata) if metadata else table


def steps_dataframe(steps: dict, path=None):
    """The per-step columns as a pandas DataFrame (vectors: a numpy array per row); one
    UserError line where pandas is not installed (pandas is not a dependency: pyarrow is)."""
    try:
        import pandas as pd
    except ImportError:
        where = f"{path}: " if path is not None else ""
        raise UserError(f"{where}to_pandas() needs pandas, which is not installed: pip install pandas "
                        "(to_arrow() needs only pyarrow)") from None
    columns = {}
    for name, values in steps.items():
        v = np.asarray(values)
        columns[name] = list(v) if v.ndim == 2 else v
    return pd.DataFrame(columns)

"""``read_run(...).to_arrow()`` and ``.to_pandas()``: every step field round-trips (values,
NaN, vectors, text); without pandas (it is not a dependency) ``to_pandas()`` is one line
saying to install it."""

import sys

import numpy as np
import pytest

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.logs import schema
from torobo_sim.logs.reader import read_run



@pytest.fixture(scope="module")
def log(tmp_path_factory):
    from torobo_sim.runner.closed_loop import run_episode

    out = tmp_path_factory.mktemp("tables") / "run.mcap"
    run_episode("task1", paths.MODELS_DIR / "pfsm_seed0.pt", steps=12, out_path=out, log_transforms=False)
    return read_run(out)


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape
    if a.dtype.kind in "US" or b.dtype.kind in "US" or a.dtype == object:
        return a.astype(str).tolist() == b.astype(str).tolist()
    return np.array_equal(a, b, equal_nan=True)


def test_to_arrow_round_trips_every_step_field(log):
    table = log.to_arrow()
    assert table.num_rows == len(log) == 12
    assert table.column_names == list(log.steps)
    assert set(log.steps) >= set(schema.REQUIRED_STEP_FIELDS)
    assert np.isnan(log.steps["x_human"]).all() and np.isnan(log.steps["human_share"]).all()  # free phase: NaN in play
    for name, values in log.steps.items():
        back = np.array(table[name].to_pylist())
        assert _same(back, values), name
        if np.asarray(values).ndim == 2:
            assert table.schema.field(name).type.list_size == values.shape[1], name
    assert table.schema.field("step").type == "int64" and str(table.schema.field("phase").type) == "string"
    assert b"task_sha256" in table.schema.metadata  # the run record travels with the table


def test_to_pandas_round_trips_every_step_field(log):  # pandas: a test dependency (pyproject.toml)
    df = log.to_pandas()
    assert list(df.columns) == list(log.steps) and len(df) == len(log)
    for name, values in log.steps.items():
        col = df[name]
        back = np.stack(col.to_numpy()) if np.asarray(values).ndim == 2 else col.to_numpy()
        assert _same(back, values), name


def test_to_pandas_without_pandas_is_one_line(log, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # as where pandas is not installed: its import fails
    with pytest.raises(UserError, match="pip install pandas") as e:
        log.to_pandas()
    assert "\n" not in str(e.value) and str(log.path) in str(e.value)

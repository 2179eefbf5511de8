"""The numerics version cannot be forgotten: a short canonical run's step records, fingerprinted,
match the stored golden file made under the code's numerics version (``runner.golden``).

When this fails after a change to the loop's numbers: bump ``torobo_sim/numerics.py``'s
NUMERICS_VERSION and run ``.venv/bin/python -m torobo_sim.runner.golden --write --force``."""

import json

import numpy as np
import pytest

from torobo_sim.numerics import NUMERICS_VERSION
from torobo_sim.runner import golden


def test_the_golden_file_names_the_codes_numerics_version():
    assert golden.problems(golden.read_golden()) == [], "rerun python -m torobo_sim.runner.golden --write --force"


def test_the_canonical_run_matches_the_golden_fingerprint():
    diff = golden.problems(golden.read_golden(), golden.golden_fingerprint())
    assert diff == [], ("the loop's numerics changed: bump torobo_sim.numerics.NUMERICS_VERSION and rerun "
                        "python -m torobo_sim.runner.golden --write --force\n" + "\n".join(diff[:10]))


def test_the_fingerprint_sees_one_changed_value():
    steps = {"a": np.array([1.0, 2.0, np.nan]), "v": np.ones((3, 4)), "s": np.array(["x", "y", "z"])}
    fp = golden.fingerprint(steps)
    assert set(fp) == {"a", "v"} and fp["a"] == [1.5, 2.5]  # NaN ignored, text left out
    moved = golden.fingerprint({**steps, "v": np.ones((3, 4)) + np.eye(3, 4) * 1e-6})
    assert golden.differences(fp, fp) == [] and golden.differences(fp, moved) != []


def test_a_golden_file_of_another_version_is_refused(tmp_path):
    path = tmp_path / "numerics.json"
    path.write_text(json.dumps({"numerics_version": NUMERICS_VERSION - 1, "fingerprint": {"a": [1.0, 1.0]}}))
    found = golden.problems(golden.read_golden(path), {"a": [1.0, 1.0]})
    assert found == [f"golden file made under numerics version {NUMERICS_VERSION - 1}, the code has {NUMERICS_VERSION}"]
    path.write_text("{}")
    with pytest.raises(golden.UserError, match="expected numerics_version and fingerprint"):
        golden.read_golden(path)

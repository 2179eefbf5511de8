"""The golden run: a short canonical run whose step records fingerprint the loop's numerics.

The run: the default task (``env.task.default_task()``), its data's seed-0 model
(``models/<data>_seed0.pt``), policy fixed-high (no stochastic switching, so the last-bit
differences between CPUs stay tiny), ``STEPS`` steps, seed 0. Its fingerprint: for every
numeric field of the step records, the mean and the mean of squares over all rows and
components (NaNs ignored). ``tests/golden/numerics.json`` holds the fingerprint with the
``NUMERICS_VERSION`` it was made under; ``tests/test_golden.py`` fails when the code's
numerics version differs from the file's, or the fingerprint differs (rtol ``RTOL``).

When the numerics change on purpose: bump ``torobo_sim.numerics.NUMERICS_VERSION``, then

    .venv/bin/python -m torobo_sim.runner.golden --write

(``--force`` to replace the file; without ``--write`` it prints the fingerprint and how far it
is from the stored one).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from torobo_sim import paths
from torobo_sim.errors import UserError
from torobo_sim.fileio import check_output_path, write_json
from torobo_sim.numerics import NUMERICS_VERSION

STEPS = 300
SEED = 0
POLICY = "fixed-high"
RTOL = 1e-7
GOLDEN_FILE = paths.ROOT / "tests" / "golden" / "numerics.json"


def canonical_run(out_path) -> Path:
    """Run the golden run into ``out_path``; returns the log's path."""
    from torobo_sim.env.task import default_task
    from torobo_sim.runner.closed_loop import run_episode

    task = default_task()
    model = paths.MODELS_DIR / f"{task.data}_seed0.pt"
    res = run_episode(task, model, policy=POLICY, seed=SEED, steps=STEPS, out_path=out_path, log_transforms=False)
    if res.interrupted or res.steps != STEPS:
        raise UserError(f"golden run: ended after {res.steps} of {STEPS} steps")
    return Path(res.path)


def fingerprint(steps: dict) -> dict:
    """field -> [mean, mean of squares] over every row and component of each numeric step
    field (NaNs ignored; a field with no finite value gives [None, None])."""
    out = {}
    for name in sorted(steps):
        a = np.asarray(steps[name])
        if a.dtype.kind not in "fiu":
            continue
        a = a.astype(float).ravel()
        a = a[np.isfinite(a)]
        out[name] = [float(a.mean()), float(np.mean(a * a))] if a.size else [None, None]
    return out


def golden_fingerprint() -> dict:
    """The fingerprint of a fresh golden run (in a temporary folder)."""
    from torobo_sim.logs.reader import read_run

    with tempfile.TemporaryDirectory() as d:
        log = canonical_run(Path(d) / "golden.mcap")
        return fingerprint(read_run(log, states=False).steps)


def read_golden(path=GOLDEN_FILE) -> dict:
    """The stored golden file: {"numerics_version", "run", "fingerprint"}."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: no golden file (write_golden makes it: see torobo_sim.runner.golden)") from None
    except json.JSONDecodeError as e:
        raise UserError(f"{path}: not JSON ({e})") from None
    if not isinstance(data, dict) or not {"numerics_version", "fingerprint"} <= set(data):
        raise UserError(f"{path}: expected numerics_version and fingerprint")
    return data


def differences(stored: dict, fresh: dict, rtol: float = RTOL) -> list[str]:
    """One line per field whose fingerprint moved beyond ``rtol`` (or that one side lacks)."""
    out = []
    for name in sorted(set(stored) | set(fresh)):
        if name not in stored or name not in fresh:
            out.append(f"{name}: only in the {'fresh run' if name in fresh else 'golden file'}")
            continue
        for what, a, b in zip(("mean", "mean of squares"), stored[name], fresh[name]):
            if (a is None) != (b is None) or (a is not None and not np.isclose(b, a, rtol=rtol, atol=0.0)):
                out.append(f"{name} {what}: golden {a!r}, now {b!r}")
    return out


def problems(stored: dict, fresh: dict | None = None, numerics_version: int = NUMERICS_VERSION) -> list[str]:
    """Why the golden file ``stored`` does not hold for the code: its numerics version is not
    the code's, or (``fresh``: a fingerprint) the fingerprint moved (``differences``)."""
    out = []
    if stored["numerics_version"] != numerics_version:
        out.append(f"golden file made under numerics version {stored['numerics_version']}, the code has "
                   f"{numerics_version}")
    if fresh is not None:
        out += differences(stored["fingerprint"], fresh)
    return out


def write_golden(path=GOLDEN_FILE, force: bool = False) -> Path:
    """Run the golden run and store its fingerprint with the code's numerics version."""
    path = check_output_path(Path(path), force)
    data = {"numerics_version": NUMERICS_VERSION,
            "run": {"task": "default_task()", "model": "models/<data>_seed0.pt", "policy": POLICY, "seed": SEED,
                    "steps": STEPS},
            "fingerprint": golden_fingerprint()}
    write_json(path, data)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m torobo_sim.runner.golden", description=__doc__.split("\n\n")[0])
    p.add_argument("--write", action="store_true", help=f"store the fingerprint in {GOLDEN_FILE}")
    p.add_argument("--force", action="store_true", help="replace an existing golden file")
    args = p.parse_args(argv)
    try:
        if args.write:
            print(f"-> {write_golden(force=args.force)} (numerics version {NUMERICS_VERSION})")
            return 0
        found = problems(read_golden(), golden_fingerprint())
        print("\n".join(found) if found else f"golden run unchanged (numerics version {NUMERICS_VERSION})")
        return 1 if found else 0
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

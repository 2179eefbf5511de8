"""render, record-kinesthetic and bench sim commands (CLI level)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

CLI = [str(Path(sys.executable).with_name("torobo-sim"))]


def _cli(*args):
    return subprocess.run(CLI + list(args), capture_output=True, text=True)


def test_record_kinesthetic_writes_npz_and_refuses_overwrite(tmp_path):
    out = tmp_path / "k.npz"
    r = _cli("record-kinesthetic", "--seed", "7", "--steps", "20", "--out", str(out))
    assert r.returncode == 0, r.stderr
    z = np.load(out)
    assert z["x"].shape == (20, 4) and z["x"].dtype == np.float32 and z["q"].shape == (20, 4)
    assert int(z["seed"]) == 7 and int(z["steps"]) == 20
    meta = json.loads(str(z["meta"]))
    assert meta["seed"] == 7 and meta["kind"] == "kinesthetic"
    before = out.read_bytes()
    r = _cli("record-kinesthetic", "--seed", "8", "--steps", "20", "--out", str(out))
    assert r.returncode == 2 and "--force" in r.stderr and "Traceback" not in r.stderr
    assert out.read_bytes() == before
    assert list(tmp_path.iterdir()) == [out]  # no temp files left behind


def test_render_refuses_overwrite_and_missing_folder(tmp_path):
    out = tmp_path / "scene.png"
    out.write_bytes(b"keep")
    r = _cli("render", "--out", str(out))
    assert r.returncode == 2 and "exists (use --force" in r.stderr and "Traceback" not in r.stderr
    assert out.read_bytes() == b"keep"
    r = _cli("render", "--out", str(tmp_path / "nope" / "x.png"))
    assert r.returncode == 2 and "does not exist" in r.stderr


def test_render_writes_a_png(tmp_path):
    out = tmp_path / "scene.png"
    r = _cli("render", "--out", str(out), "--width", "64", "--height", "48")
    if r.returncode == 2 and "cannot render headless" in r.stderr:
        import pytest
        pytest.skip("no headless GL here")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_sim_quick_reports_all_paths():
    from torobo_sim.bench import sim

    res = sim.run(quick=True)
    for key in ("physics", "physics+controller", "physics+controller+human", "Simulation.step, compiled loop",
                "Simulation.step, Python loop"):
        assert res[key]["x_real_time_median"] > 0
    assert res["compiled_over_python"] > 0

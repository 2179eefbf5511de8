"""replay: the .rrd, read back with rerun's own reader, holds the expected entities, one
row per step, the logged values, and geometry placed by MuJoCo's conventions."""

import numpy as np
import pytest
from rerun.chunk import RrdReader

from torobo_sim.analysis import synthetic
from torobo_sim.cli import main
from torobo_sim.logs.rerun_scene import SERIES_PATHS, body_archetypes
from torobo_sim.logs.scene import rotate
from conftest import STUDY  # the shipped task files, by name

STEPS = 120


def read_back(path):
    """entity path -> (rows on the step timeline, list of record batches, has static rows)."""
    out = {}
    for chunk in RrdReader(path).store().stream():
        rows, batches, static = out.get(str(chunk.entity_path), (0, [], False))
        if chunk.is_static:
            static = True
        else:
            rows += chunk.num_rows
        batches.append(chunk.to_record_batch())
        out[str(chunk.entity_path)] = (rows, batches, static)
    return out


def column(batches, name):
    vals = []
    for b in batches:
        if name in b.schema.names:
            vals += b.column(name).to_pylist()
    return vals


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    log = synthetic.write_simulated(d / "run.mcap", "task1", "m0", "adaptive", steps=STEPS, robot=True)
    assert main(["replay", str(log), "--out", str(d / "run.rrd")]) == 0
    return log, d / "run.rrd"


def test_entities_and_row_counts(recording):
    _, rrd = recording
    ent = read_back(rrd)
    bodies = list(dict.fromkeys(g["body"] for g in synthetic.GEOMETRY))
    for body in bodies:
        assert ent[f"/world/robot/{body}"][0] == STEPS  # one pose per step
    kinds = {(g["body"], g["type"]) for g in synthetic.GEOMETRY}
    plural = {"box": "boxes", "capsule": "capsules", "sphere": "spheres", "cylinder": "cylinders"}
    for body, kind in kinds:
        rows, _, static = ent[f"/world/robot/{body}/{plural[kind]}"]
        assert static and rows == 0
    assert ent["/world/human_force"][0] == STEPS
    for path in SERIES_PATHS.values():
        assert ent[f"/{path}"][0] == STEPS, path
    for i in range(4):
        assert ent[f"/joints/x{i}/observed"][0] == STEPS
        assert ent[f"/joints/x{i}/predicted"][0] == STEPS - 1  # x_pred[t-1] shown at step t


def test_values_round_trip(recording):
    from torobo_sim.logs.reader import read_run

    log, rrd = recording
    s = read_run(log).steps
    ent = read_back(rrd)
    torque = [v[0] for v in column(ent["/plots/excess_torque"][1], "Scalars:scalars")]
    assert np.allclose(torque, s["excess_torque"])
    colours = [v[0] for v in column(ent["/plots/w"][1], "SeriesLines:colors")]
    high = np.isclose(s["w"], 1.0)
    green, orange = 0x2CA02CFF, 0xFF7F0EFF
    assert colours == [green if h else orange for h in high]
    arrows = column(ent["/world/human_force"][1], "Arrows3D:vectors")
    assert np.allclose(np.array(arrows[7]), 0.01 * s["human_force_vec"][7].reshape(2, 3))
    origins = column(ent["/world/human_force"][1], "Arrows3D:origins")
    assert np.allclose(np.array(origins[7]), s["hand_pos"][7].reshape(2, 3))
    pred = [v[0] for v in column(ent["/joints/x2/predicted"][1], "Scalars:scalars")]
    assert np.allclose(pred, s["x_pred"][:-1, 2])


def test_capsule_placed_by_mujoco_convention():
    # a capsule along the body's y axis (90 deg about x), centred at (0, 0.1, 0), half-length 0.2
    q = [np.cos(np.pi / 4), -np.sin(np.pi / 4), 0.0, 0.0]
    assert np.allclose(rotate(q, [0, 0, 1]), [0, 1, 0])
    geom = {"body": "b", "type": "capsule", "size": [0.05, 0.2, 0], "pos": [0, 0.1, 0], "quat": q, "rgba": [1, 0, 0, 1]}
    arch = body_archetypes([geom, {"body": "b", "type": "plane", "size": [1, 1, 1]}])["b"]
    assert set(arch) == {"capsules"}  # planes are not drawn
    cap = arch["capsules"]
    assert np.allclose(cap.lengths.as_arrow_array().to_pylist(), [0.4])
    base = np.array(cap.translations.as_arrow_array().to_pylist()[0])
    assert np.allclose(base, [0, -0.1, 0])  # rerun's capsule starts at its origin, runs along +z


def test_replay_refuses_bad_input(tmp_path, capsys):
    (tmp_path / "bad.mcap").write_bytes(b"\x89MCAP0\r\n garbage")
    assert main(["replay", str(tmp_path / "bad.mcap"), "--out", str(tmp_path / "bad.rrd")]) == 2
    assert "bad.mcap" in capsys.readouterr().err
    assert not (tmp_path / "bad.rrd").exists() and not list(tmp_path.glob(".bad.rrd*"))
    log = synthetic.write_simulated(tmp_path / "ok.mcap", STUDY["task3"], "m", "adaptive", steps=20)  # no robot logged
    assert main(["replay", str(log), "--out", str(tmp_path / "ok.rrd")]) == 0
    assert main(["replay", str(log), "--out", str(tmp_path / "ok.rrd")]) == 2  # exists, no --force
    ent = read_back(tmp_path / "ok.rrd")
    assert ent["/plots/excess_torque"][0] == 20 and not any(k.startswith("/world/robot") for k in ent)


def test_a_log_without_w_low_is_refused_not_guessed(tmp_path, capsys):
    """The regime needs w_L (w >= sqrt(w_H w_L)): no second rule from w_H alone."""
    reg = synthetic.as_task(STUDY["task1"]).values
    del reg["w_low"]
    cols = {"phase": np.array(["free"] * 10), "w": np.ones(10)}
    log = synthetic.write_log(tmp_path / "no_w_low.mcap", "task1", "m0", "adaptive", cols, regulation=reg)
    assert main(["replay", str(log), "--out", str(tmp_path / "x.rrd")]) == 2
    assert "lacks w_high/w_low" in capsys.readouterr().err and not (tmp_path / "x.rrd").exists()

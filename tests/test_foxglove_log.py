"""The run log is Foxglove-native: decoded with the foxglove schemas, its SceneUpdate channel
has one entity per body on the /tf frames with primitives the size of the MJCF geoms, the
human's force is drawn as arrows coloured by regime, and all 16 joints are logged per step."""

import numpy as np
import pytest
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader

from torobo_sim import paths
from torobo_sim.logs import schema
from torobo_sim.logs.reader import read_run, read_transforms
from torobo_sim.logs.scene import FORCE_SCALE, rotate
from torobo_sim.regime import RGB as REGIME_RGB
from torobo_sim.robot import model as rm
from torobo_sim.robot.joints import ALL_JOINTS, OBSERVED_JOINTS

STEPS = 130  # task1: 100 free steps, then the human imposes primitive A


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    from torobo_sim.runner.closed_loop import run_episode

    out = tmp_path_factory.mktemp("fox") / "run.mcap"
    run_episode("task1", paths.MODELS_DIR / "pfsm_seed0.pt", steps=STEPS, out_path=out)
    return out


def raw_messages(path, topic):
    """(schema name, message bytes) of every message on ``topic``, read with plain mcap."""
    with open(path, "rb") as f:
        return [(s.name, m.data) for s, _c, m in make_reader(f).iter_messages(topics=[topic])]


def test_robot_scene_has_one_entity_per_body_sized_as_the_mjcf(run_log):
    msgs = raw_messages(run_log, schema.ROBOT_SCENE_TOPIC)
    assert len(msgs) == 1 and msgs[0][0] == "foxglove.SceneUpdate"
    update = SceneUpdate.FromString(msgs[0][1])
    frames, *_ = read_transforms(run_log)
    entities = {e.id: e for e in update.entities}
    assert sorted(entities) == sorted(frames)  # every /tf frame, once
    geoms = rm.geom_table(rm.load_model())  # the MJCF itself, through MuJoCo
    for body in frames:
        e = entities[body]
        assert e.frame_id == body and e.frame_locked
        mine = [g for g in geoms if g["body"] == body]
        want_cubes = sorted(tuple(np.round(2 * np.array(g["size"]), 6)) for g in mine if g["type"] == "box")
        want_cyl = sorted((round(2 * g["size"][0], 6), round(2 * g["size"][1], 6))
                          for g in mine if g["type"] in ("cylinder", "capsule"))
        want_sph = sorted([round(2 * g["size"][0], 6) for g in mine if g["type"] == "sphere"]
                          + [round(2 * g["size"][0], 6) for g in mine if g["type"] == "capsule"] * 2)
        assert sorted(tuple(np.round([c.size.x, c.size.y, c.size.z], 6)) for c in e.cubes) == want_cubes
        assert sorted((round(c.size.x, 6), round(c.size.z, 6)) for c in e.cylinders) == want_cyl
        assert all(abs(c.size.x - c.size.y) < 1e-12 for c in e.cylinders)
        assert sorted(round(s.size.x, 6) for s in e.spheres) == want_sph
        # a capsule's end spheres sit at pos +- R(quat) (0, 0, half-length), in the body frame
        for g in (g for g in mine if g["type"] == "capsule"):
            for sign in (-1, 1):
                end = np.array(g["pos"]) + sign * rotate(g["quat"], [0, 0, g["size"][1]])
                assert any(np.allclose([s.pose.position.x, s.pose.position.y, s.pose.position.z], end, atol=1e-9)
                           for s in e.spheres)


def test_human_force_arrows_follow_the_logged_force_and_regime(run_log):
    s = read_run(run_log).steps
    msgs = [SceneUpdate.FromString(b) for name, b in raw_messages(run_log, schema.HUMAN_FORCE_TOPIC)]
    assert len(msgs) == STEPS
    n_arrows = 0
    for t, update in enumerate(msgs):
        (entity,) = update.entities
        assert entity.frame_id == "world"
        forces = s["human_force_vec"][t].reshape(2, 3)
        hands = s["hand_pos"][t].reshape(2, 3)
        pushed = [i for i in range(2) if np.linalg.norm(forces[i]) > 1e-6]
        assert len(entity.arrows) == len(pushed)
        if t < 100:
            assert not entity.arrows  # free generation: nobody touches the robot
        rgb = np.array(REGIME_RGB["high" if s["w"][t] >= 0.1 else "low"]) / 255
        for a, i in zip(entity.arrows, pushed):
            p, q = a.pose.position, a.pose.orientation
            assert np.allclose([p.x, p.y, p.z], hands[i])
            direction = rotate([q.w, q.x, q.y, q.z], [1, 0, 0])
            assert np.allclose(direction, forces[i] / np.linalg.norm(forces[i]), atol=1e-9)
            assert np.isclose(a.shaft_length + a.head_length, FORCE_SCALE * np.linalg.norm(forces[i]))
            assert np.allclose([a.color.r, a.color.g, a.color.b], rgb)
            n_arrows += 1
    assert n_arrows > 20  # the human pulls through most of steps 100-129


def test_all_sixteen_joints_per_step(run_log):
    s = read_run(run_log).steps
    msgs = raw_messages(run_log, schema.JOINTS_TOPIC)
    assert len(msgs) == STEPS and {name for name, _ in msgs} == {"foxglove.JointStates"}
    obs_idx = [ALL_JOINTS.index(j) for j in OBSERVED_JOINTS]
    for t, (_, data) in enumerate(msgs):
        js = JointStates.FromString(data)
        assert [j.name for j in js.joints] == list(ALL_JOINTS)
        q = np.array([j.position for j in js.joints])
        assert np.allclose(q[obs_idx], s["q_true"][t])  # the same instant as the step record
        assert all(j.HasField("velocity") and j.HasField("effort") for j in js.joints)


def test_layout_in_docs_is_the_generated_one_and_names_real_channels(run_log):
    import json
    import re

    from torobo_sim.logs.foxglove_layout import layout_json

    shipped = (paths.ROOT / "docs" / "foxglove_layout.json").read_text()
    assert shipped == layout_json()  # regenerate: python -m torobo_sim.logs.foxglove_layout docs/foxglove_layout.json
    lay = json.loads(shipped)
    with open(run_log, "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    panels = lay["configById"]
    assert set(panels["3D!robot"]["topics"]) <= topics
    step = read_run(run_log).steps
    for name, cfg in panels.items():
        for path in cfg.get("paths", []):
            topic, field = re.fullmatch(r"(/[\w/]+)\.(\w+(?:\[\d+\])?)", path["value"]).groups()
            assert topic in topics, path
            base, _, index = field.partition("[")
            column = step[base]
            assert column.ndim == (2 if index else 1) and (not index or int(index[:-1]) < column.shape[1]), path

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(lay["layout"])) == sorted(panels)  # every panel placed once

"""Foxglove-native messages of a run log, built from plain arrays (no torch, no MuJoCo): the
robot's geoms as ``foxglove.SceneUpdate`` entities attached to the ``/tf`` frames, the human's
force as arrows coloured by regime, and all joints as ``foxglove.JointStates``.

Geoms come as the runner's geometry table (``robot.model.geom_table``: body, type, MuJoCo size
triple, pos and quat wxyz in the body frame, rgba). MuJoCo's conventions: a sphere's size is
(r), an ellipsoid's and a box's are half-extents, a cylinder's and a capsule's are (radius,
half-length) along the geom's local z, centred at ``pos``. Foxglove's primitives take full
sizes (diameters, extents, height), its cylinder runs along its local z as MuJoCo's does, and
it has no capsule: a capsule is drawn as its cylinder plus a sphere on each end.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.ArrowPrimitive_pb2 import ArrowPrimitive
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.JointState_pb2 import JointState
from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive

from torobo_sim.regime import RGB as REGIME_RGB

WORLD_FRAME = "world"
HUMAN_FORCE_ENTITY = "human_force"
FORCE_SCALE = 0.01  # m of arrow per N of force
WRIST_LABELS = ("left wrist", "right wrist")
_ARROW_SHAFT_D, _ARROW_HEAD_D, _ARROW_HEAD_MAX = 0.012, 0.03, 0.04  # m
_MIN_FORCE = 1e-6  # N: below this a wrist draws no arrow


def rotate(quat_wxyz, v) -> np.ndarray:
    """Rotate vector v by the unit quaternion q (w, x, y, z): v' = q v q*."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float)
    u = np.array([x, y, z])
    v = np.asarray(v, dtype=float)
    return v + 2.0 * np.cross(u, np.cross(u, v) + w * v)


def quat_x_to(direction) -> np.ndarray:
    """Unit quaternion (w, x, y, z) turning +x onto ``direction`` (a non-zero 3-vector):
    q = normalise(1 + x.d, x cross d) for unit d; a half turn about z when d = -x."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    w = 1.0 + d[0]
    if w < 1e-9:
        return np.array([0.0, 0.0, 0.0, 1.0])
    q = np.array([w, 0.0, -d[2], d[1]])  # (1 + x.d, x cross d) with x = (1, 0, 0)
    return q / np.linalg.norm(q)


def _set_pose(pose, pos, quat_wxyz) -> None:
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in pos)
    w, x, y, z = (float(v) for v in quat_wxyz)
    pose.orientation.w, pose.orientation.x, pose.orientation.y, pose.orientation.z = w, x, y, z


def _set_colour(colour, rgba) -> None:
    r, g, b, a = (float(min(1.0, max(0.0, c))) for c in (list(rgba) + [1.0] * 4)[:4])
    colour.r, colour.g, colour.b, colour.a = r, g, b, a


def _set_size(size, xyz) -> None:
    size.x, size.y, size.z = (float(v) for v in xyz)


def stamp_ns(time: float, offset_ns: int = 0) -> int:
    """A message time in integer ns: the simulated ``time`` (s) rounded to ns, plus the log's
    ``offset_ns`` (``logs.provenance``: its creation time), added as integers (no float
    rounding of a 10^18 ns total)."""
    return int(round(time * 1e9)) + int(offset_ns)


def _stamp(timestamp, time: float, offset_ns: int = 0) -> None:
    sec, nsec = divmod(stamp_ns(time, offset_ns), 1_000_000_000)
    timestamp.seconds, timestamp.nanos = int(sec), int(nsec)


def _add_sphere(entity, pos, quat, diameters, rgba) -> None:
    s = SpherePrimitive()
    _set_pose(s.pose, pos, quat)
    _set_size(s.size, diameters)
    _set_colour(s.color, rgba)
    entity.spheres.append(s)


def add_geom(entity: SceneEntity, geom: dict) -> bool:
    """Add one geom of the table to ``entity`` as Foxglove primitives; False for a type that
    is not drawn (plane, mesh)."""
    kind = geom.get("type")
    size = np.array((list(geom.get("size", [])) + [0.0, 0.0, 0.0])[:3], dtype=float)
    pos = np.asarray(geom.get("pos", [0.0, 0.0, 0.0]), dtype=float)
    quat = np.asarray(geom.get("quat", [1.0, 0.0, 0.0, 0.0]), dtype=float)
    rgba = geom.get("rgba") or [0.7, 0.7, 0.7, 1.0]
    if kind == "sphere":
        _add_sphere(entity, pos, quat, [2 * size[0]] * 3, rgba)
    elif kind == "ellipsoid":
        _add_sphere(entity, pos, quat, 2 * size, rgba)
    elif kind == "box":
        c = CubePrimitive()
        _set_pose(c.pose, pos, quat)
        _set_size(c.size, 2 * size)
        _set_colour(c.color, rgba)
        entity.cubes.append(c)
    elif kind in ("cylinder", "capsule"):
        c = CylinderPrimitive(bottom_scale=1.0, top_scale=1.0)
        _set_pose(c.pose, pos, quat)
        _set_size(c.size, [2 * size[0], 2 * size[0], 2 * size[1]])
        _set_colour(c.color, rgba)
        entity.cylinders.append(c)
        if kind == "capsule":  # the two hemispherical ends, as whole spheres
            axis = rotate(quat, [0.0, 0.0, size[1]])
            for end in (pos - axis, pos + axis):
                _add_sphere(entity, end, quat, [2 * size[0]] * 3, rgba)
    else:
        return False
    return True


def robot_scene(geoms: list[dict], time: float = 0.0, offset_ns: int = 0) -> SceneUpdate:
    """One entity per body that has drawn geoms: id and frame_id the body's name (its
    ``/tf`` child frame), frame-locked so it moves with the frame, no lifetime (it stays)."""
    update = SceneUpdate()
    entities = {}
    for g in geoms:
        body = g.get("body")
        if not body:
            continue
        if body not in entities:
            e = SceneEntity(id=body, frame_id=body, frame_locked=True)
            _stamp(e.timestamp, time, offset_ns)
            entities[body] = e
        add_geom(entities[body], g)
    for e in entities.values():
        if len(e.spheres) + len(e.cubes) + len(e.cylinders):
            update.entities.append(e)
    return update


def force_arrows(hand_pos, force_vec, regime: str, time: float, offset_ns: int = 0) -> SceneUpdate:
    """The human's force at each wrist: an arrow from the wrist (``hand_pos`` (2, 3) m, world)
    along the force (``force_vec`` (2, 3) N, world), FORCE_SCALE m per N, coloured by
    ``regime`` ('high' or 'low'). One entity in the world frame, replaced every step; a wrist
    without force draws nothing."""
    update = SceneUpdate()
    e = SceneEntity(id=HUMAN_FORCE_ENTITY, frame_id=WORLD_FRAME)
    _stamp(e.timestamp, time, offset_ns)
    rgb = REGIME_RGB[regime]
    for p, f in zip(np.asarray(hand_pos, float).reshape(2, 3), np.asarray(force_vec, float).reshape(2, 3)):
        magnitude = float(np.linalg.norm(f))
        if magnitude < _MIN_FORCE:
            continue
        length = FORCE_SCALE * magnitude
        head = min(0.3 * length, _ARROW_HEAD_MAX)
        a = ArrowPrimitive(shaft_length=length - head, shaft_diameter=_ARROW_SHAFT_D,
                           head_length=head, head_diameter=_ARROW_HEAD_D)
        _set_pose(a.pose, p, quat_x_to(f))
        _set_colour(a.color, [c / 255 for c in rgb] + [1.0])
        e.arrows.append(a)
    update.entities.append(e)
    return update


def joint_states(names, time: float, position, velocity=None, effort=None, offset_ns: int = 0) -> JointStates:
    """All joints at one step: angle (rad), velocity (rad/s) and motor torque (N*m) each;
    stamped at ``time`` + ``offset_ns`` (``stamp_ns``)."""
    msg = JointStates()
    _stamp(msg.timestamp, time, offset_ns)
    position = np.asarray(position, dtype=float)
    velocity = None if velocity is None else np.asarray(velocity, dtype=float)
    effort = None if effort is None else np.asarray(effort, dtype=float)
    for i, name in enumerate(names):
        j = JointState(name=str(name), position=float(position[i]))
        if velocity is not None:
            j.velocity = float(velocity[i])
        if effort is not None:
            j.effort = float(effort[i])
        msg.joints.append(j)
    return msg

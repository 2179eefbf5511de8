"""The MuJoCo model of the robot: loading, index maps, the hold posture (the MJCF keyframe
``hold``), and two read-outs for logging and replay (link poses, geom table).

The human's grasp points are named here (``HAND_SITES``), once.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from torobo_sim.paths import SCENE_XML
from torobo_sim.robot.joints import ALL_JOINTS, OBSERVED_JOINTS, denormalise

# Grasp points of the scripted human: on each forearm (arm link_5), 4 cm above the wrist.
HAND_SITES = ("left_hand_site", "right_hand_site")
HAND_BODIES = ("left_arm/link_5", "right_arm/link_5")
HOLD_KEY = "hold"  # the keyframe in torobo.xml that holds the posture

PHYSICS_DT = 0.002          # s, 500 Hz
SUBSTEPS = 50               # physics steps per network step
NETWORK_DT = PHYSICS_DT * SUBSTEPS  # 0.1 s, 10 Hz

_GEOM_TYPES = {int(mujoco.mjtGeom.mjGEOM_PLANE): "plane", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
               int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule", int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
               int(mujoco.mjtGeom.mjGEOM_BOX): "box", int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}


def load_model(path: Path | str = SCENE_XML) -> mujoco.MjModel:
    """Compile the scene (default) or ``ROBOT_XML``; checks the joint order matches joints.py."""
    model = mujoco.MjModel.from_xml_path(str(path))
    names = tuple(model.joint(i).name for i in range(model.njnt))
    if names != ALL_JOINTS:
        raise RuntimeError(f"{path}: joint order {names} differs from joints.ALL_JOINTS")
    if abs(model.opt.timestep - PHYSICS_DT) > 1e-12:
        raise RuntimeError(f"{path}: timestep {model.opt.timestep} != {PHYSICS_DT}")
    return model


def joint_qpos_index(model: mujoco.MjModel, names=ALL_JOINTS) -> np.ndarray:
    """qpos addresses of the named joints."""
    return np.array([model.jnt_qposadr[model.joint(n).id] for n in names])


def joint_dof_index(model: mujoco.MjModel, names=ALL_JOINTS) -> np.ndarray:
    """qvel/dof addresses of the named joints."""
    return np.array([model.jnt_dofadr[model.joint(n).id] for n in names])


def observed_dof_index(model: mujoco.MjModel) -> np.ndarray:
    """dof addresses of OBSERVED_JOINTS, in that order."""
    return joint_dof_index(model, OBSERVED_JOINTS)


def hold_posture(model: mujoco.MjModel, x_observed=np.zeros(4)) -> np.ndarray:
    """Full qpos (nq,): the MJCF keyframe ``hold`` for the 12 unobserved joints, the observed
    joints at ``denormalise(x_observed)`` (default: the working-range centre, where the
    keyframe has them)."""
    q = model.key(HOLD_KEY).qpos.copy()
    q[joint_qpos_index(model, OBSERVED_JOINTS)] = denormalise(np.asarray(x_observed, dtype=float))
    return q


def torque_limits(model: mujoco.MjModel) -> np.ndarray:
    """(nv, 2) torque limits (N*m) of the motor driving each dof (from the actuators' ctrlrange)."""
    lim = np.zeros((model.nv, 2))
    for a in range(model.nu):
        dof = model.jnt_dofadr[model.actuator_trnid[a, 0]]
        lim[dof] = model.actuator_ctrlrange[a]
    return lim


def robot_body_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the robot's bodies (base_link and everything under it)."""
    root = model.body("base_link").id
    return np.array([b for b in range(model.nbody) if model.body_rootid[b] == root or b == root])


def robot_links(model: mujoco.MjModel) -> tuple[np.ndarray, list[str]]:
    """(ids, names) of the robot's bodies (``robot_body_ids``), the links ``link_poses`` reads."""
    ids = robot_body_ids(model)
    return ids, [model.body(i).name for i in ids]


def link_poses(model: mujoco.MjModel, data: mujoco.MjData, links: tuple | None = None):
    """World poses of the robot's links (after mj_forward/mj_kinematics).

    Returns ``(names, pos, quat)``: body names (n,), world positions (n, 3) in m, world
    orientations (n, 4) as unit quaternions w, x, y, z. ``links``: ``robot_links(model)``,
    looked up once by a caller that reads the poses every step (default: looked up now).
    """
    ids, names = robot_links(model) if links is None else links
    return list(names), data.xpos[ids].copy(), data.xquat[ids].copy()


def geom_table(model: mujoco.MjModel, group: int | None = 2) -> list[dict]:
    """The model's geoms for a replay viewer: one dict per geom (visual group by default;
    ``group=None`` for all) with keys ``body`` (name), ``type`` (plane/sphere/capsule/
    cylinder/box/ellipsoid), ``size`` (MuJoCo size triple: radius, half-length, half-extents),
    ``pos`` (3, in the body frame, m), ``quat`` (4, wxyz, in the body frame), ``rgba`` (4)."""
    out = []
    for g in range(model.ngeom):
        if group is not None and model.geom_group[g] != group:
            continue
        matid = model.geom_matid[g]
        rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
        out.append({
            "name": model.geom(g).name,
            "body": model.body(model.geom_bodyid[g]).name,
            "type": _GEOM_TYPES.get(int(model.geom_type[g]), "other"),
            "size": model.geom_size[g].tolist(),
            "pos": model.geom_pos[g].tolist(),
            "quat": model.geom_quat[g].tolist(),
            "rgba": [float(v) for v in rgba],
        })
    return out

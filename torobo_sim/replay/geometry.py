"""The robot's geoms, as logged in the run's ``geometry`` metadata record, turned into
rerun primitives in each body's frame (no MuJoCo: the MJCF's geoms travel in the log)."""

from __future__ import annotations

import json

import numpy as np
import rerun as rr

from torobo_sim.logs.scene import rotate

GEOMETRY_METADATA = "geometry"
DRAWN_TYPES = ("sphere", "ellipsoid", "box", "capsule", "cylinder")


def logged_geoms(metadata: dict) -> list[dict]:
    """The list of geoms of a log (``geometry`` record, key ``geoms``); [] if absent."""
    rec = metadata.get(GEOMETRY_METADATA)
    if not rec:
        return []
    raw = rec.get("geoms", next(iter(rec.values())))
    geoms = json.loads(raw) if isinstance(raw, str) else raw
    return [g for g in geoms if isinstance(g, dict) and "body" in g]


def xyzw(quat_wxyz) -> np.ndarray:
    """MuJoCo's w, x, y, z quaternion(s) in rerun's x, y, z, w order."""
    q = np.asarray(quat_wxyz, dtype=float)
    return q[..., [1, 2, 3, 0]]


def _colour(g) -> list[int]:
    rgba = g.get("rgba") or [0.7, 0.7, 0.7, 1.0]
    return [int(round(255 * max(0.0, min(1.0, c)))) for c in rgba]


def body_archetypes(geoms: list[dict]) -> dict:
    """body -> {kind: archetype}: each body's geoms grouped by kind, posed in the body frame.

    MuJoCo conventions: sphere size (r), ellipsoid and box half-extents, capsule and
    cylinder (radius, half-length) along the geom's local z, centred at ``pos``. Rerun's
    capsule runs from its origin along +z, so its origin is pos - R(q) (0, 0, half-length)."""
    grouped = {}
    for g in geoms:
        kind = g.get("type")
        if kind not in DRAWN_TYPES:
            continue
        grouped.setdefault(g["body"], {}).setdefault(kind, []).append(g)
    out = {}
    for body, kinds in grouped.items():
        arch = {}
        for kind, gs in kinds.items():
            size = np.array([list(g["size"]) + [0.0] * (3 - len(g["size"])) for g in gs], dtype=float)
            pos = np.array([g.get("pos", [0, 0, 0]) for g in gs], dtype=float)
            quat = np.array([g.get("quat", [1, 0, 0, 0]) for g in gs], dtype=float)
            colours = [_colour(g) for g in gs]
            if kind in ("sphere", "ellipsoid"):
                half = np.repeat(size[:, :1], 3, axis=1) if kind == "sphere" else size
                arch["ellipsoids" if kind == "ellipsoid" else "spheres"] = rr.Ellipsoids3D(
                    half_sizes=half, centers=pos, quaternions=xyzw(quat), colors=colours, fill_mode="solid")
            elif kind == "box":
                arch["boxes"] = rr.Boxes3D(half_sizes=size, centers=pos, quaternions=xyzw(quat), colors=colours,
                                           fill_mode="solid")
            elif kind == "capsule":
                base = np.array([p - rotate(q, [0.0, 0.0, s[1]]) for p, q, s in zip(pos, quat, size)])
                arch["capsules"] = rr.Capsules3D(lengths=2 * size[:, 1], radii=size[:, 0], translations=base,
                                                 quaternions=xyzw(quat), colors=colours)
            elif kind == "cylinder":
                arch["cylinders"] = rr.Cylinders3D(lengths=2 * size[:, 1], radii=size[:, 0], centers=pos,
                                                   quaternions=xyzw(quat), colors=colours, fill_mode="solid")
        out[body] = arch
    return out

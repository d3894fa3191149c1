"""meshcat scene of a compiled MuJoCo model: one node per body, its geoms as children.

Geometry comes from the compiled :class:`mujoco.MjModel` only (``geom_type``, ``geom_size``,
``geom_rgba``, ``geom_pos``/``geom_quat`` in the body frame); body poses come from
``mj_kinematics`` (``xpos``, ``xquat``). meshcat has no capsule: a capsule is drawn as a
cylinder and two spheres. three.js cylinders lie along their local y axis, MuJoCo's along z,
so cylinders get a fixed rotation of +90 deg about x.
"""

from __future__ import annotations

import meshcat.geometry as mg
import meshcat.transformations as mtf
import mujoco
import numpy as np

__all__ = ["add_model", "body_transforms", "body_path", "SUPPORTED_GEOMS"]

_G = mujoco.mjtGeom
SUPPORTED_GEOMS = (_G.mjGEOM_SPHERE, _G.mjGEOM_CAPSULE, _G.mjGEOM_CYLINDER, _G.mjGEOM_BOX,
                   _G.mjGEOM_ELLIPSOID)
_Y_TO_Z = mtf.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0])  # three.js y axis onto MuJoCo z


def body_path(model: mujoco.MjModel, body: int) -> str:
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body)
    return name if name else f"body{body}"


def _pose(pos, quat) -> np.ndarray:
    T = mtf.quaternion_matrix(np.asarray(quat, dtype=float))  # (w, x, y, z), as MuJoCo
    T[:3, 3] = pos
    return T


def _material(rgba, opacity: float) -> mg.MeshLambertMaterial:
    r, g, b = (int(round(255 * float(c))) for c in rgba[:3])
    alpha = float(rgba[3]) * opacity
    return mg.MeshLambertMaterial(color=(r << 16) | (g << 8) | b, opacity=alpha,
                                  transparent=alpha < 1.0, depthWrite=alpha >= 1.0)


def add_model(vis, model: mujoco.MjModel, *, opacity: float = 1.0,
              groups: tuple[int, ...] | None = None) -> list[int]:
    """Adds every supported geom of ``model`` under ``vis[<body name>]`` and returns the ids
    of the bodies that carry geometry (their transforms are what an animation moves).
    ``groups`` limits the geoms drawn to those visual groups (None: all)."""
    if not 0.0 < opacity <= 1.0:
        raise ValueError(f"opacity must be in (0, 1], got {opacity!r}")
    bodies: list[int] = []
    for g in range(model.ngeom):
        gtype = int(model.geom_type[g])
        if gtype not in SUPPORTED_GEOMS:
            continue
        if groups is not None and int(model.geom_group[g]) not in groups:
            continue
        body = int(model.geom_bodyid[g])
        if body not in bodies:
            bodies.append(body)
        node = vis[body_path(model, body)][f"geom{g}"]
        size = model.geom_size[g]
        mat = _material(model.geom_rgba[g], opacity)
        local = _pose(model.geom_pos[g], model.geom_quat[g])
        if gtype == _G.mjGEOM_SPHERE:
            node.set_object(mg.Sphere(float(size[0])), mat)
            node.set_transform(local)
        elif gtype == _G.mjGEOM_BOX:
            node.set_object(mg.Box((2.0 * size).tolist()), mat)
            node.set_transform(local)
        elif gtype == _G.mjGEOM_ELLIPSOID:
            node.set_object(mg.Ellipsoid(size.tolist()), mat)
            node.set_transform(local)
        else:  # cylinder or capsule: size = (radius, half length)
            radius, half = float(size[0]), float(size[1])
            node["shaft"].set_object(mg.Cylinder(2.0 * half, radius), mat)
            node["shaft"].set_transform(_Y_TO_Z)
            node.set_transform(local)
            if gtype == _G.mjGEOM_CAPSULE:
                for end, z in (("end0", -half), ("end1", half)):
                    node[end].set_object(mg.Sphere(radius), mat)
                    node[end].set_transform(mtf.translation_matrix([0.0, 0.0, z]))
    return bodies


def body_transforms(model: mujoco.MjModel, qpos: np.ndarray, bodies: list[int]) -> np.ndarray:
    """World transforms ``(N, len(bodies), 4, 4)`` of ``bodies`` for poses ``qpos``
    ``(N, nq)``, by ``mj_kinematics``."""
    qpos = np.atleast_2d(qpos)
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos must have shape (N, {model.nq}), got {qpos.shape}")
    data = mujoco.MjData(model)
    out = np.empty((qpos.shape[0], len(bodies), 4, 4))
    for k, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for j, b in enumerate(bodies):
            out[k, j] = _pose(data.xpos[b], data.xquat[b])
    return out

"""Checks and projections on a compiled Falcon model: loop misfit, mobility, platform
rotation, the motion basis of the closed chain and the gravity torques at the motors.

Everything reads element names from :mod:`falcon_twin.model.names`, so it applies to any
model :func:`falcon_twin.model.build` produces.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from falcon_twin.model import names

__all__ = [
    "ModelIndex",
    "set_platform_force",
    "loop_jacobian",
    "loop_misfit",
    "limited_hinges",
    "mobility",
    "motion_basis",
    "platform_rotation",
    "gravity_torques",
]


@dataclass(frozen=True)
class ModelIndex:
    """Addresses of the named elements of a compiled model."""

    motor_qpos: np.ndarray  # (3,) qpos addresses of theta1
    motor_dof: np.ndarray  # (3,) dof addresses of theta1
    platform_body: int
    platform_qpos: int  # first of 7 (position, quaternion)
    platform_dof: int  # first of 6 (linear, angular)
    loop_sites: np.ndarray  # (n_loops, 2) site ids (rod end, platform ball)

    @classmethod
    def of(cls, model: mujoco.MjModel) -> ModelIndex:
        motors = [model.joint(n) for n in names.MOTOR_JOINTS]
        free = model.joint(names.PLATFORM_JOINT)
        pairs = []
        for e in range(model.neq):
            if (model.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT
                    and model.eq_objtype[e] == mujoco.mjtObj.mjOBJ_SITE):
                pairs.append((model.eq_obj1id[e], model.eq_obj2id[e]))
        return cls(
            motor_qpos=np.array([j.qposadr[0] for j in motors]),
            motor_dof=np.array([j.dofadr[0] for j in motors]),
            platform_body=model.body(names.PLATFORM).id,
            platform_qpos=int(free.qposadr[0]),
            platform_dof=int(free.dofadr[0]),
            loop_sites=np.array(pairs, dtype=int).reshape(-1, 2),
        )


def loop_jacobian(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Jacobian ``(3 n_loops, nv)`` of the loop closure residuals (site-based connects);
    needs ``mj_kinematics``/``mj_forward`` done on ``data``."""
    idx = ModelIndex.of(model)
    rows = []
    j1, j2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    for s1, s2 in idx.loop_sites:
        mujoco.mj_jacSite(model, data, j1, None, s1)
        mujoco.mj_jacSite(model, data, j2, None, s2)
        rows.append(j1 - j2)
    return np.vstack(rows) if rows else np.zeros((0, model.nv))


def loop_misfit(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Largest distance (m) between the two balls of any loop (equality violation)."""
    idx = ModelIndex.of(model)
    if len(idx.loop_sites) == 0:
        return 0.0
    d = data.site_xpos[idx.loop_sites[:, 0]] - data.site_xpos[idx.loop_sites[:, 1]]
    return float(np.max(np.linalg.norm(d, axis=-1)))


def limited_hinges(model: mujoco.MjModel) -> np.ndarray:
    """Joint ids of the hinges with a range (the joint stops: motors and knees, not the rods'
    hinges), in joint order."""
    return np.flatnonzero(model.jnt_limited.astype(bool)
                          & (model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE))


def _null_space(J: np.ndarray, rtol: float) -> np.ndarray:
    nv = J.shape[1]
    if J.shape[0] == 0:
        return np.eye(nv)
    _, sv, vt = np.linalg.svd(J)
    rank = int(np.sum(sv > rtol * max(sv[0], 1e-300)))
    return vt[rank:].T


def mobility(model: mujoco.MjModel, data: mujoco.MjData, rtol: float = 1e-9) -> int:
    """Degrees of freedom left by the loops: ``nv - rank(loop Jacobian)``."""
    return _null_space(loop_jacobian(model, data), rtol).shape[1]


def motion_basis(model: mujoco.MjModel, data: mujoco.MjData, rtol: float = 1e-9) -> np.ndarray:
    """Basis ``N`` ``(nv, 3)`` of the velocities the loops allow, scaled so that its motor rows
    are the identity: ``qvel = N theta1_dot`` (model without the probe)."""
    Z = _null_space(loop_jacobian(model, data), rtol)
    idx = ModelIndex.of(model)
    if Z.shape[1] != 3:
        raise ValueError(f"motion_basis needs a 3-DOF model, this one has {Z.shape[1]} DOF")
    return Z @ np.linalg.inv(Z[idx.motor_dof])


def platform_rotation(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Rotation angle (rad) of the platform from its home orientation."""
    q = data.xquat[ModelIndex.of(model).platform_body]
    return float(2.0 * np.arctan2(np.linalg.norm(q[1:]), abs(q[0])))


def gravity_torques(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Motor torques (3,) N m that hold the assembled model still against gravity:
    ``N^T qfrc_bias`` at zero velocity (virtual work over the loops' motion basis), the
    MuJoCo counterpart of eq 42's ``G``. Uses and restores ``data.qvel``."""
    qvel = data.qvel.copy()
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    N = motion_basis(model, data)
    tau = N.T @ data.qfrc_bias
    data.qvel[:] = qvel
    mujoco.mj_forward(model, data)
    return tau


def set_platform_force(data, index: ModelIndex, force, torque=None) -> None:
    """An external force (3,) N and torque (3,) N m (default zero) on the platform body, at its
    origin, base frame: ``xfrc_applied`` (a hand pushing the robot); it stays until changed."""
    f = np.asarray(force, dtype=float)
    t = np.zeros(3) if torque is None else np.asarray(torque, dtype=float)
    if f.shape != (3,) or t.shape != (3,) or not (np.all(np.isfinite(f))
                                                    and np.all(np.isfinite(t))):
        raise ValueError(f"force and torque must be finite (3,) vectors, got {force!r}, "
                         f"{torque!r}")
    data.xfrc_applied[index.platform_body] = np.concatenate([f, t])

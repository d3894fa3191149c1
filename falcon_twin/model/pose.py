"""Joint positions of the generated model from the thesis's angles (the mapping of its keyframe).

The generator (:mod:`falcon_twin.model.mjcf`) defines every hinge with ``ref`` at its home angle,
so ``qpos`` reads: motor hinge ``theta1``, knee hinge ``theta2 - theta1`` (the thesis's theta2 is
absolute), both rod hinges ``theta3``, the platform's free joint at the platform point with
identity orientation, the probe's passive joints (when present) at zero.

A run log stores only the three actuated angles ``theta1``; :func:`poses_from_theta1` gives the
whole closed-loop pose from them analytically: the forward geometry (``kinematics.forward``)
gives the platform point, the inverse geometry (eqs 8-13 with ERRATA E1-E3) the angles of every
leg, and :func:`qpos_from_angles` the joints. The replay and system identification share it.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from falcon_twin import kinematics
from falcon_twin.kinematics import wrap_angle
from falcon_twin.model import names
from falcon_twin.params import FalconParams
from falcon_twin.workspace import home_position

__all__ = ["qpos_from_angles", "PoseFrames", "poses_from_theta1"]


def qpos_from_angles(model: mujoco.MjModel, xyz, theta1, theta2, theta3) -> np.ndarray:
    """``qpos`` ``(N, nq)`` of ``model`` from platform points ``(N, 3)`` m and the thesis
    angles ``(N, 3)`` rad of every leg (theta2 absolute), joint by joint by name."""
    xyz = np.atleast_2d(np.asarray(xyz, dtype=float))
    th1, th2, th3 = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (theta1, theta2, theta3))
    qpos = np.tile(model.qpos0, (xyz.shape[0], 1))
    for k, leg in enumerate(names.LEGS):
        qpos[:, model.joint(names.motor_joint(leg)).qposadr[0]] = th1[:, k]
        qpos[:, model.joint(names.knee_joint(leg)).qposadr[0]] = wrap_angle(th2[:, k] - th1[:, k])
        for which in names.RODS:
            qpos[:, model.joint(names.rod_joint(leg, which)).qposadr[0]] = th3[:, k]
    adr = model.joint(names.PLATFORM_JOINT).qposadr[0]
    qpos[:, adr:adr + 3] = xyz
    qpos[:, adr + 3:adr + 7] = [1.0, 0.0, 0.0, 0.0]
    for jname in names.PROBE_JOINTS:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, jname)
        if jid >= 0:
            qpos[:, model.jnt_qposadr[jid]] = 0.0
    return qpos


class PoseFrames(NamedTuple):
    """``qpos`` ``(N, nq)`` of the model, platform points ``xyz`` ``(N, 3)`` m and ``ok``
    ``(N,)``: False where the forward geometry did not converge (the previous good pose is
    held there, or home before the first good one)."""

    qpos: np.ndarray
    xyz: np.ndarray
    ok: np.ndarray


def poses_from_theta1(model: mujoco.MjModel, params: FalconParams, theta1) -> PoseFrames:
    """Full poses ``(N, nq)`` from actuated angles ``(N, 3)`` rad (see the module docstring)."""
    theta1 = np.atleast_2d(np.asarray(theta1, dtype=float))
    if theta1.shape[-1] != 3:
        raise ValueError(f"theta1 must have shape (N, 3), got {theta1.shape}")
    home = home_position(params)
    fk = kinematics.forward(params, theta1, guess=home)
    ok = fk.converged.copy()
    xyz = fk.xyz.copy()
    last = home
    for k in range(len(xyz)):  # hold the last good point where FK failed
        if ok[k]:
            last = xyz[k]
        else:
            xyz[k] = last
    ik = kinematics.inverse(params, xyz)
    return PoseFrames(qpos_from_angles(model, xyz, ik.theta1, ik.theta2, ik.theta3), xyz, ok)

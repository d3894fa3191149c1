"""Joint positions of the generated model from the thesis's angles (the mapping of its keyframe).

The generator (:mod:`falcon_twin.model.mjcf`) defines every hinge with ``ref`` at its home angle,
so ``qpos`` reads: motor hinge ``theta1``, knee hinge ``theta2 - theta1`` (the thesis's theta2 is
absolute), both rod hinges ``theta3``, the platform's free joint at the platform point with
identity orientation, the probe's passive joints (when present) at zero.
"""

from __future__ import annotations

import mujoco
import numpy as np

from falcon_twin.kinematics import wrap_angle
from falcon_twin.model import names

__all__ = ["qpos_from_angles"]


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

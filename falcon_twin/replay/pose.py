"""Full MuJoCo poses of the generated model from logged actuated angles.

A run log stores only the three actuated angles ``theta1``. The whole closed-loop pose follows
from them analytically: the forward geometry (``kinematics.forward``) gives the platform point,
the inverse geometry (eqs 8-13 with ERRATA E1-E3) gives ``theta1, theta2, theta3`` of every leg,
and :func:`falcon_twin.model.qpos_from_angles` maps these onto the model's joints as in its
``home`` keyframe: motor hinge ``theta1``, knee hinge ``theta2 - theta1``, both
rod hinges ``theta3``, the platform's free joint at the point with identity orientation, the
probe's passive joints at zero.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from falcon_twin import kinematics
from falcon_twin.model import qpos_from_angles
from falcon_twin.params import FalconParams
from falcon_twin.workspace import home_position

__all__ = ["PoseFrames", "poses_from_theta1", "qpos_from_angles"]  # qpos_from_angles: re-export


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

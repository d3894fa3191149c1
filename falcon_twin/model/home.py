"""The assembled home pose of a parameter set: where the generated model starts.

The default home position is the workspace's (:func:`falcon_twin.workspace.home_position`, a
central usable point of the axis ``(0, 0, z)``). At home every leg must close within its joint
ranges, with the knee outward (all ``B_i / a > B_MARGIN``, ERRATA E3) and away from a parallel
singularity (``|det A_r| >= DET_MARGIN``, the workspace's margin); otherwise the model is not
built and :class:`AssemblyError` says which parameter fails and why.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from falcon_twin import kinematics, workspace
from falcon_twin.params import FalconParams

__all__ = ["AssemblyError", "HomePose", "home_pose", "DET_MARGIN", "B_MARGIN"]

#: smallest ``|det A_r|`` accepted at home (the usable workspace's margin, eqs 22-26)
DET_MARGIN = workspace.DET_MARGIN
#: smallest ``B_i / a = sin(th2 - th1) sin(th3)`` accepted at home (eq 27)
B_MARGIN = 0.05


class AssemblyError(ValueError):
    """A parameter set cannot be assembled into a model: home unreachable, a leg that cannot
    close, or a home at (or too near) a singularity. The message names the parameter."""


class HomePose(NamedTuple):
    """Analytic pose at home: platform point ``xyz`` (3,) m and the angles (3,) rad of every
    leg (thesis convention, theta2 absolute), with ``det_Ar`` and the diagonal ``B`` (3,)."""

    xyz: np.ndarray
    theta1: np.ndarray
    theta2: np.ndarray
    theta3: np.ndarray
    det_Ar: float
    B: np.ndarray


def home_pose(params: FalconParams, xyz=None) -> HomePose:
    """Analytic pose (IGM, eqs 8-13 with ERRATA E1-E3) at ``xyz`` (default
    :func:`falcon_twin.workspace.home_position`). Raises :class:`AssemblyError` naming the
    parameter and the reason when the axis has no home, a leg cannot close, a joint range is
    violated or the pose is singular."""
    if xyz is None:
        try:
            xyz = workspace.home_position(params)
        except ValueError as exc:
            raise AssemblyError(f"no home position: {exc}") from None
    xyz = np.asarray(xyz, dtype=float)
    if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
        raise AssemblyError(f"home must be a finite point of shape (3,), got {xyz!r}")
    try:
        ik = kinematics.inverse_point(params, xyz, check_limits=True)
    except kinematics.UnreachableError as exc:
        raise AssemblyError(f"home: {exc}") from None
    A, B = kinematics.constraint_matrices(params, ik)
    det = float(np.linalg.det(A))
    mm = ", ".join(f"{v * 1e3:.2f}" for v in xyz)
    if np.any(B / params.a <= B_MARGIN):
        i = int(np.argmin(B))
        raise AssemblyError(
            f"home ({mm}) mm is singular or knee-inward: leg {i + 1} has B/a = "
            f"{B[i] / params.a:.3g} <= {B_MARGIN} (eq 27; link a = {params.a:.4g} m)"
        )
    if abs(det) < DET_MARGIN:
        raise AssemblyError(
            f"home ({mm}) mm is too near a parallel singularity: det A_r = {det:.3g}, "
            f"|det A_r| must exceed {DET_MARGIN} (eqs 22-26)"
        )
    return HomePose(xyz, ik.theta1.copy(), ik.theta2.copy(), ik.theta3.copy(), det, B)

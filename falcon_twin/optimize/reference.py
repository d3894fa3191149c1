"""The plain numpy reference of Algorithm 1's inner loop, built on :mod:`falcon_twin.kinematics`.

Slow and obvious on purpose: the fast kernel (:mod:`falcon_twin.optimize.kernel`) is tested
against it. It shares the inverse model with the rest of the package; the tests also hold an
implementation of Algorithm 1 that shares nothing (``tests/algorithm1_independent.py``).
For one design and one shift ``z`` it shifts a copy of the cloud (ERRATA E12), runs
:func:`kinematics.inverse` (reachability on the arccos arguments, and with ``joint_limits``
the joint ranges of the parameters), :func:`kinematics.jacobian` and
:func:`kinematics.manipulability` (eq 44) at the reached points, and for the well-posed
quantities :func:`kinematics.constraint_matrices` (``det A_r``) and
:func:`kinematics.condition_number`.

Eq 44 is evaluated as ``|det J|``, which equals ``sqrt(det(J J^T))`` for the square ``J`` of
this robot. :func:`kinematics.manipulability` forms ``det(J J^T)`` first; its relative error
grows like ``eps cond(J)^2`` and reaches 1e-8 at the near-singular designs of Table 3
(``|det A_r|`` about 1e-5), too coarse to check a kernel at 1e-9. Both are returned by
:func:`reference_w` and agree to 1e-6 relative on every reached point of the tested grids.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from falcon_twin import kinematics
from falcon_twin.params import FalconParams

__all__ = ["CostTerms", "design_params", "reference_mode_sign", "reference_terms", "reference_w"]

_AXIS_SAMPLES = 801  # same rule as falcon_twin.workspace.home_position


class CostTerms(NamedTuple):
    """Everything Algorithm 1 and the well-posed mode need from one (design, z).

    ``reached``: points inside the workspace (IGM solution within the joint limits).
    ``sum_w``: sum of eq 44 over them. ``good``: reached points in the working assembly mode
    with ``|det A_r| >= det_margin``; ``sum_w_good``, ``sum_inv_cond``: sums over those.
    ``min_abs_det``: smallest ``|det A_r|`` over reached points (inf if none).
    """

    reached: int
    sum_w: float
    good: int
    sum_w_good: float
    sum_inv_cond: float
    min_abs_det: float


def design_params(base: FalconParams, a: float, b: float, d: float, r: float,
                  pv0: float) -> FalconParams:
    """``base`` with the five optimised lengths replaced (metres); c, s, phi, limits kept."""
    return base.replace(a=a, b=b, d=d, r=r, pv0=pv0, name="design")


def reference_mode_sign(params: FalconParams, *, joint_limits: bool = True) -> float:
    """Sign of ``det A_r`` at the within-limits axis point of largest ``|det A_r|``; 0 if the
    axis has no such point (the mode rule of :func:`falcon_twin.workspace.home_position`).
    ``joint_limits=False``: over the reachable axis points."""
    reach = params.a + params.b + 2 * params.d
    z = np.linspace(1e-4, 2.0 * reach, _AXIS_SAMPLES)
    pts = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=-1)
    ik = kinematics.inverse(params, pts)
    ok = ik.within_limits if joint_limits else ik.reachable
    if not np.any(ok):
        return 0.0
    det = kinematics.det_Ar(params, pts)
    return float(np.sign(det[ok][np.argmax(np.abs(det[ok]))]))


def reference_terms(params: FalconParams, cloud_xyz, z: float, *, det_margin: float = 0.05,
                    mode_sign: float | None = None, wellposed: bool = True,
                    joint_limits: bool = True) -> CostTerms:
    """Reference evaluation of one design at one shift ``z`` (metres). A point counts where
    the inverse model exists for every leg, and with ``joint_limits`` also inside the joint
    ranges of ``params``."""
    xyz = np.array(cloud_xyz, dtype=float, copy=True)  # ERRATA E12: shift a copy
    xyz[:, 2] += z  # Algorithm 1 line 9
    ik = kinematics.inverse(params, xyz)  # line 10
    ok = ik.within_limits if joint_limits else ik.reachable  # line 11
    pts = xyz[ok]
    if len(pts) == 0:
        return CostTerms(0, 0.0, 0, 0.0, 0.0, np.inf)
    J = kinematics.jacobian(params, xyz=pts)
    w = np.abs(np.linalg.det(J))  # eq 44 (= sqrt(det(J J^T)) for square J), line 13
    if not wellposed:
        return CostTerms(int(ok.sum()), float(w.sum()), 0, 0.0, 0.0, np.inf)
    sign = (reference_mode_sign(params, joint_limits=joint_limits) if mode_sign is None
            else mode_sign)
    A, _ = kinematics.constraint_matrices(params, kinematics.inverse(params, pts))
    det = np.linalg.det(A)
    good = (det * sign > 0) & (np.abs(det) >= det_margin)
    inv_cond = 1.0 / kinematics.condition_number(J[good])
    return CostTerms(int(ok.sum()), float(w.sum()), int(good.sum()), float(w[good].sum()),
                     float(inv_cond.sum()), float(np.abs(det).min()))


def reference_w(params: FalconParams, xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq 44 at the reachable points of ``xyz (N, 3)``: ``(mask (N,), |det J|,
    kinematics.manipulability(J))``, the last two at the masked points."""
    ik = kinematics.inverse(params, xyz)
    J = kinematics.jacobian(params, xyz=np.asarray(xyz)[ik.within_limits])
    return ik.within_limits, np.abs(np.linalg.det(J)), kinematics.manipulability(J)

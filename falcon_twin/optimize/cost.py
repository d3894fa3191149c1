"""The cost of Algorithm 1 for one parameter set (thesis section 4.3, ERRATA E9 and E12)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from falcon_twin.optimize.kernel import evaluate_designs
from falcon_twin.params import FalconParams

__all__ = ["cost", "CostDetails", "cost_details"]


def cost(params: FalconParams, cloud_xyz, z: float, *,
         joint_limits: bool = False) -> tuple[float, int]:
    """``(mean manipulability over reached points, points reached)`` of Algorithm 1.

    The cloud ``(N, 3)`` (metres, robot base frame) is shifted by ``z`` along the base's z
    axis on a copy (Algorithm 1 line 9 with ERRATA E12: the caller's array is never changed,
    so shifts do not accumulate). A point is reached (line 11) when the inverse geometric
    model has a solution for every leg (both arccos arguments in [-1, 1], ERRATA E3); the
    thesis states no joint ranges, so they are ignored unless ``joint_limits`` is True (then
    the point must also lie inside the joint ranges of ``params``). The manipulability is
    eq 44 (ERRATA E9), ``sqrt(det(J J^T))``. The mean is NaN when no point is reached.
    """
    d = cost_details(params, cloud_xyz, z, wellposed=False, joint_limits=joint_limits)
    return d.mean_w, d.reached


class CostDetails(NamedTuple):
    """One parameter set on a cloud: ``reached``, ``mean_w`` (faithful cost), and with
    ``wellposed``: ``good`` points (reached, working mode, ``|det A_r| >= det_margin``),
    ``mean_inv_cond`` (mean 1/cond(J) over good points), ``mean_w_good``, ``min_abs_det``
    (over reached points)."""

    n_points: int
    reached: int
    mean_w: float
    good: int
    mean_w_good: float
    mean_inv_cond: float
    min_abs_det: float


def cost_details(params: FalconParams, cloud_xyz, z: float, *, wellposed: bool = True,
                 det_margin: float = 0.05, joint_limits: bool = True) -> CostDetails:
    """All the measures of one parameter set (see :class:`CostDetails`). Unlike :func:`cost`,
    points count only inside the joint ranges by default (the well-posed and designer's
    rule); ``joint_limits=False`` counts every point the inverse model reaches."""
    design = np.array([[params.a, params.b, params.d, params.r, params.pv0]])
    out = evaluate_designs(params, cloud_xyz, design, [float(z)], wellposed=wellposed,
                           det_margin=det_margin, joint_limits=joint_limits)
    n = int(np.asarray(cloud_xyz).shape[0])
    reached = int(out.reached[0, 0])
    good = int(out.good[0, 0])
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_w = out.sum_w[0, 0] / reached if reached else np.nan
        mean_wg = out.sum_w_good[0, 0] / good if good else np.nan
        mean_ic = out.sum_inv_cond[0, 0] / good if good else np.nan
    return CostDetails(n, reached, float(mean_w), good, float(mean_wg), float(mean_ic),
                       float(out.min_abs_det[0, 0]) if wellposed else np.nan)

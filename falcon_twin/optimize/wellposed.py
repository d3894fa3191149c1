"""The well-posed optimisation (ERRATA, "the cost itself is ill-posed").

Algorithm 1 maximises the mean of ``w = |det J| = prod|B_i| / |det A_r|`` (eq 44), which grows
without bound near a parallel singularity (``det A_r -> 0``) and as ``k^3`` with every length
``k``. The well-posed problem used here instead:

    maximise   mean of 1/cond(J) over the good points            (scale-free, in (0, 1])
    subject to good points >= coverage * N                       (coverage as a constraint)

where a point is *good* when it is reached (IGM solution within the joint ranges, Algorithm 1
line 11), ``det A_r`` has the sign of the design's working assembly mode, and
``|det A_r| >= det_margin`` (a singularity margin; the rows of ``A_r`` are unit vectors, so
``|det A_r| <= 1``). The grid search finds the best grid sets; scipy's
``differential_evolution`` then polishes each of the ``top_k`` best in a box of one grid step
around it (clipped to the grid's range, the design space), over the continuous
``[a, b, d, r, pv0, z]``, with the grid set as a member of the
initial population (so a polish never ends worse than its start). Infeasible candidates score
``(missing good points) / N > 0``, worse than any feasible one (scores in [-1, 0)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import differential_evolution

from falcon_twin.optimize.cost import CostDetails, cost_details
from falcon_twin.optimize.grid import PARAM_NAMES, Grid, resolve_grid
from falcon_twin.optimize.kernel import evaluate_designs
from falcon_twin.optimize.search import (
    DEFAULT_COVERAGE,
    DEFAULT_DET_MARGIN,
    SearchResult,
    grid_search,
)
from falcon_twin.params import FalconParams

__all__ = ["PolishResult", "WellPosedResult", "polish", "wellposed_optimize"]

_MIN_LENGTH = 1e-3  # m, lower bound of a, b, d, r in the continuous search


@dataclass
class PolishResult:
    """One continuous polish: start and end (parameter dicts, metres), their details."""

    start: dict[str, float]
    x: dict[str, float]
    start_details: CostDetails
    details: CostDetails
    nfev: int
    message: str


@dataclass
class WellPosedResult:
    """The well-posed optimisation: the grid search, every polish, and the winner."""

    search: SearchResult
    polished: list[PolishResult] = field(default_factory=list)

    @property
    def best(self) -> PolishResult:
        return max(self.polished, key=lambda p: p.details.mean_inv_cond)

    def params(self, name: str = "wellposed") -> FalconParams:
        x = self.best.x
        return self.search.base.replace(a=x["a"], b=x["b"], d=x["d"], r=x["r"], pv0=x["pv0"],
                                        name=name)

    @property
    def z(self) -> float:
        return self.best.x["z"]


def _objective(base, cloud_xyz, min_good, det_margin, joint_limits=True):
    n = len(cloud_xyz)

    def f(x):
        x = np.atleast_2d(np.asarray(x).T)  # (S, 6) from DE's (6, S)
        out = evaluate_designs(base, cloud_xyz, x[:, :5], x[:, 5:6], wellposed=True,
                               det_margin=det_margin, cond_min_good=min_good,
                               joint_limits=joint_limits)
        good = out.good[:, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            score = -out.sum_inv_cond[:, 0] / good
        return np.where(good >= min_good, score, (min_good - good) / n)

    return f


def polish(base: FalconParams, cloud_xyz, start: dict[str, float],
           box: dict[str, tuple[float, float]], *,
           coverage: float = DEFAULT_COVERAGE, det_margin: float = DEFAULT_DET_MARGIN,
           seed: int = 0, maxiter: int = 40, popsize: int = 10,
           joint_limits: bool = True) -> PolishResult:
    """Polish one parameter set with differential evolution in ``box`` (``(low, high)``
    metres per parameter); see the module docstring. ``joint_limits``: points count only
    inside the joint ranges of ``base`` (default)."""
    cloud_xyz = np.asarray(cloud_xyz, dtype=float)
    min_good = int(np.ceil(coverage * len(cloud_xyz) - 1e-9))
    bounds = []
    for n in PARAM_NAMES:
        lo, hi = box[n]
        if n in ("a", "b", "d", "r"):
            lo = max(lo, _MIN_LENGTH)
        if not hi > lo:
            hi = lo + 1e-6
        bounds.append((lo, hi))
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    x0 = np.array([start[n] for n in PARAM_NAMES])
    # Inside the box by a hair: scipy rejects an x0 that rounds outside it when scaled.
    x0 = np.clip(x0, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
    f = _objective(base, cloud_xyz, min_good, det_margin, joint_limits)
    res = differential_evolution(f, bounds, x0=x0, seed=seed, maxiter=maxiter,
                                 popsize=popsize, tol=1e-7, polish=False, vectorized=True,
                                 updating="deferred", init="sobol")
    x = dict(zip(PARAM_NAMES, (float(v) for v in res.x), strict=True))
    if f(res.x[:, None])[0] > f(x0[:, None])[0]:  # never worse than the start
        x = dict(zip(PARAM_NAMES, (float(v) for v in x0), strict=True))

    def details(p):
        prm = base.replace(a=p["a"], b=p["b"], d=p["d"], r=p["r"], pv0=p["pv0"])
        return cost_details(prm, cloud_xyz, p["z"], det_margin=det_margin,
                            joint_limits=joint_limits)

    return PolishResult(dict(start), x, details(start), details(x), int(res.nfev),
                        str(res.message))


def _box(grid: Grid, point: dict[str, float]) -> dict[str, tuple[float, float]]:
    # One grid step around the point, clipped to the grid's range (the design space).
    out = {}
    for n in PARAM_NAMES:
        v = getattr(grid, n)
        if v.size > 1:
            step = float(np.min(np.diff(v)))
            out[n] = (max(point[n] - step, float(v[0])), min(point[n] + step, float(v[-1])))
        else:
            half = 0.1 * abs(point[n]) or 0.005
            out[n] = (point[n] - half, point[n] + half)
    return out


def wellposed_optimize(base, cloud_xyz, grid="table2", *, coverage: float = DEFAULT_COVERAGE,
                       det_margin: float = DEFAULT_DET_MARGIN, top_k: int = 3, seed: int = 0,
                       maxiter: int = 40, popsize: int = 10, search: SearchResult | None = None,
                       **search_kwargs) -> WellPosedResult:
    """Grid search in well-posed mode, then :func:`polish` of the ``top_k`` best feasible
    sets. Pass an existing well-posed ``search`` to skip the grid run."""
    base = FalconParams.resolve(base)
    if search is None:
        search = grid_search(base, resolve_grid(grid), cloud_xyz, mode="wellposed",
                             coverage=coverage, det_margin=det_margin, **search_kwargs)
    if search.mode != "wellposed":
        raise ValueError("the search must have run in well-posed mode")
    feasible = (search.good >= search.min_good) & np.isfinite(search.mean_inv_cond)
    if not feasible.any():
        search.best_index()  # raises the explanatory RuntimeError
    score = np.where(feasible, search.mean_inv_cond, -np.inf).ravel()
    order = np.argsort(-score, kind="stable")[: max(1, int(top_k))]
    order = [k for k in order if np.isfinite(score[k])]
    result = WellPosedResult(search)
    for i, k in enumerate(order):
        start = search.grid.point(int(k))
        result.polished.append(polish(base, cloud_xyz, start, _box(search.grid, start),
                                      coverage=search.coverage, det_margin=search.det_margin,
                                      seed=seed + i, maxiter=maxiter, popsize=popsize,
                                      joint_limits=search.joint_limits))
    return result

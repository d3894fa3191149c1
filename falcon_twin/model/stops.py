"""Joint stops that keep a design in its working assembly mode, derived from its own geometry.

Within the joint ranges every platform position p has one configuration (the knee-outward root
of eqs 10-13, ERRATA E3, and theta3 of eq 9), so the configurations the robot can take are the
points p whose inverse model respects every range. The working assembly mode is the sign of
``det A_r`` (eqs 22-26) at the home point. When some configuration within the ranges has the
other sign, the robot can pass through the parallel singularity ``det A_r = 0`` into the other
mode (the optimized preset with a 170 deg knee stop did, unpowered under gravity).

:func:`working_stops` samples the configurations within the ranges (widened by
:data:`STOP_CLEARANCE`, so that a stop passed at impact still holds), marks those with
``sign * det A_r < STOP_DET`` and peels the ranges (motor ``theta1``, knee ``theta2 - theta1``,
rod ``theta3``; the same for every leg) one bound at a time until none of them is left within
the widened ranges, each time moving the bound that loses the fewest usable points
(:func:`falcon_twin.workspace.usable`) per marked point removed. The home point must stay within
the new stops by :data:`STOP_CLEARANCE`; otherwise the design is refused
(:class:`falcon_twin.model.AssemblyError`) with the configuration that blocks it.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from falcon_twin import kinematics, workspace
from falcon_twin.model.home import AssemblyError
from falcon_twin.params import FalconParams

__all__ = ["STOP_DET", "STOP_CLEARANCE", "PLATE_TOP", "WorkingStops", "working_stops"]

#: top of the base plate, m (z of the base frame): the platform is held in front of it by
#: contact (falcon_twin.model.mjcf), so configurations with the platform behind it are no
#: configurations of the robot
PLATE_TOP = -0.006

#: smallest ``sign * det A_r`` (eqs 22-26) left within the stops (widened by the clearance)
STOP_DET = 0.05
#: angle (rad) by which every stop stays clear of a configuration below :data:`STOP_DET`
STOP_CLEARANCE = np.deg2rad(3.0)
_N_SAMPLES = 2**17  # random platform positions (fixed seed) in the box around the joint ranges' set
_SEED = 20261217
# columns of the per-point extremes: (-min th1, max th1, -min knee, max knee, -min th3, max th3)
_BOUNDS = (
    ("theta1_range", 0), ("theta1_range", 1),
    ("theta2_rel_range", 0), ("theta2_rel_range", 1),
    ("theta3_range", 0), ("theta3_range", 1),
)


@dataclass(frozen=True)
class WorkingStops:
    """The stops of a design that keep it in its working assembly mode.

    ``params`` is the design with these stops as its joint ranges (unchanged when the given
    ranges already hold the mode); ``changes`` says which bounds moved, in degrees;
    ``det_min`` is the smallest ``sign * det A_r`` over the sampled configurations within the
    stops widened by :data:`STOP_CLEARANCE`; ``usable_kept`` the fraction of the sampled usable
    points of the given ranges that the stops keep; ``samples`` how many configurations were
    sampled within the widened ranges.
    """

    params: FalconParams
    mode_sign: float
    changes: tuple[str, ...]
    det_min: float
    usable_kept: float
    samples: int


def _extremes(params: FalconParams, ik: kinematics.IKResult) -> np.ndarray:
    rel = kinematics.wrap_angle(ik.theta2 - ik.theta1)
    cols = []
    for ang in (ik.theta1, rel, ik.theta3):
        cols += [-ang.min(axis=-1), ang.max(axis=-1)]
    return np.stack(cols, axis=-1)


def _limits_vector(params: FalconParams) -> np.ndarray:
    return np.array([(-1.0, 1.0)[k] * getattr(params, f)[k] for f, k in _BOUNDS])


def _widened(params: FalconParams, clearance: float) -> FalconParams:
    t3 = params.theta3_range
    return params.replace(
        theta1_range=(params.theta1_range[0] - clearance, params.theta1_range[1] + clearance),
        theta2_rel_range=(params.theta2_rel_range[0] - clearance,
                          params.theta2_rel_range[1] + clearance),
        theta3_range=(max(0.0, t3[0] - clearance), min(np.pi, t3[1] + clearance)),
    )


def _sample(params: FalconParams) -> np.ndarray:
    """Platform positions (N, 3) m whose configurations respect ``params``' ranges."""
    reach = params.a + params.b + 2.0 * params.d + abs(params.r - params.c) + params.pv0
    lo, hi = np.full(3, -reach), np.full(3, reach)
    pts = np.empty((0, 3))
    for stage in range(2):  # find the box around the set, then sample it densely
        u = np.random.default_rng(_SEED + stage).random((_N_SAMPLES // (8 - 7 * stage), 3))
        cand = lo + u * (hi - lo)
        cand = cand[kinematics.inverse(params, cand).within_limits]
        if len(cand) == 0:
            return cand
        pts = cand
        pad = 0.05 * (cand.max(axis=0) - cand.min(axis=0)) + 1e-3
        lo, hi = cand.min(axis=0) - pad, cand.max(axis=0) + pad
    return pts


def _peel(c, Xb, Xg, x_home, db, pb, params, home):
    """Move bounds ``c`` (6,) until no row of ``Xb`` lies within them widened by the clearance
    (module docstring); raises AssemblyError when the home blocks every move."""
    while True:
        threat = np.all(Xb <= c + STOP_CLEARANCE, axis=-1)
        if not threat.any():
            return c
        inside = np.all(Xg <= c, axis=-1)
        best = None
        for j in range(6):
            v = np.sort(Xb[threat, j])[::-1]
            for k in sorted({1, *(int(np.ceil(q * len(v))) for q in (0.05, 0.2, 0.5, 1.0))}):
                new = v[k - 1] - STOP_CLEARANCE - 1e-9
                if x_home[j] > new - STOP_CLEARANCE:
                    break  # this bound would come within the clearance of the home
                lost = np.count_nonzero(inside & (Xg[:, j] > new))
                removed = np.count_nonzero(v > new + STOP_CLEARANCE)
                score = (lost / removed, -removed)
                if best is None or score < best[0]:
                    best = (score, j, new)
        if best is None:
            k = np.flatnonzero(threat)[np.argmin(db[threat])]
            mm = ", ".join(f"{v * 1e3:.1f}" for v in pb[k])
            hm = ", ".join(f"{v * 1e3:.1f}" for v in home)
            raise AssemblyError(
                f"no joint stops keep design {params.name!r} in its working assembly mode: the "
                f"configuration at ({mm}) mm has sign * det A_r = {db[k]:.3f} < {STOP_DET} "
                f"(eqs 22-26) and lies within {np.degrees(STOP_CLEARANCE):.0f} deg of every "
                f"stop that still holds the home ({hm}) mm"
            )
        _, j, new = best
        c = c.copy()
        c[j] = new


def working_stops(params: FalconParams) -> WorkingStops:
    """The joint stops of ``params`` that keep it in its working assembly mode (module
    docstring). Raises ``ValueError`` naming the configuration (mm, deg) when no such stops
    keep the home point."""
    stops = _working_stops(params)
    if stops.params.name != params.name:  # the cache is keyed on the design, not its name
        stops = dataclasses.replace(stops, params=dataclasses.replace(stops.params,
                                                                      name=params.name))
    return stops


@functools.lru_cache(maxsize=64)
def _working_stops(params: FalconParams) -> WorkingStops:
    try:
        home = workspace.home_position(params)
    except ValueError as exc:
        raise AssemblyError(f"no home position: {exc}") from None
    sign = float(np.sign(kinematics.det_Ar(params, home)))
    pts = _sample(_widened(params, STOP_CLEARANCE))
    pts = pts[pts[:, 2] > PLATE_TOP]  # the base plate holds the platform in front of it
    ik = kinematics.inverse(params, pts)
    A, _ = kinematics.constraint_matrices(params, ik)
    det = sign * np.linalg.det(A)
    X = _extremes(params, ik)
    bad = det < STOP_DET
    good = (ik.within_limits & (pts[:, 2] > 0.0) & (det >= workspace.DET_MARGIN))
    Xb, Xg, db, pb = X[bad], X[good][:: max(1, int(good.sum()) // 20000)], det[bad], pts[bad]
    c = _limits_vector(params)
    x_home = _extremes(params, kinematics.inverse(params, home[None]))[0]
    n_good = int(np.count_nonzero(np.all(Xg <= c, axis=-1)))
    changes: list[str] = []
    sub = slice(None, None, max(1, len(Xb) // 3000))
    c = _peel(c, Xb[sub], Xg, x_home, db[sub], pb[sub], params, home)
    c = _peel(c, Xb, Xg, x_home, db, pb, params, home)  # whatever the subsample missed
    new_ranges = {}
    for f in ("theta1_range", "theta2_rel_range", "theta3_range"):
        k = [i for i, (g, _) in enumerate(_BOUNDS) if g == f]
        rng = (-c[k[0]], c[k[1]])
        old = getattr(params, f)
        for side, o, n in zip(("low", "high"), old, rng, strict=True):
            if abs(o - n) > 1e-12:
                changes.append(f"{f} {side} {np.degrees(o):.1f} -> {np.degrees(n):.1f} deg")
        new_ranges[f] = rng
    out = params.replace(**new_ranges) if changes else params
    all_in = np.all(X <= c + STOP_CLEARANCE, axis=-1)
    kept = int(np.count_nonzero(np.all(Xg <= c, axis=-1)))
    return WorkingStops(
        params=out, mode_sign=sign, changes=tuple(changes),
        det_min=float(det[all_in].min()) if all_in.any() else float("nan"),
        usable_kept=kept / max(n_good, 1), samples=len(pts),
    )

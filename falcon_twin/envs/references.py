"""Reference families of the environments: the Fig 19 ellipse, random smooth paths and
point-to-point moves between biopsy targets, all starting where the robot starts.

Every family is drawn from a ``numpy.random.Generator`` (the env's ``np_random``), so the same
seed gives the same reference. A reference is a
:class:`~falcon_twin.control.trajectory.Trajectory` (``traj(t) -> (x, x_dot)``, m and m/s)
whose position at ``t = 0`` is the robot's start (so an episode starts without a jump) and
whose every sample over its duration lies in the usable workspace
(:func:`falcon_twin.workspace.usable`); :func:`make_reference` checks that and redraws.

=================  ===========================================================================
family             what it is
=================  ===========================================================================
``ellipse``        thesis 6.2 / Fig 19: ``40 cos(0.5 t), 40 sin(0.5 t), 0.05 sin(0.5 t)`` mm
                   about home, entered by a minimum-jerk lead-in from home; random start phase
``random``         a random smooth path: three sinusoids per axis (0.2-1.5 Hz) faded in by a
                   minimum-jerk ramp, peak excursion ``radius`` about home
``point_to_point`` minimum-jerk moves home -> target 1 -> target 2 ..., each followed by a
                   dwell; targets are biopsy targets from :func:`biopsy_targets`
=================  ===========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from falcon_twin import workspace
from falcon_twin.control.trajectory import (
    Dwell,
    MinimumJerk,
    Sequence,
    Trajectory,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.params import FalconParams

__all__ = [
    "FAMILIES",
    "RandomSmooth",
    "biopsy_targets",
    "ellipse_reference",
    "random_smooth",
    "point_to_point",
    "make_reference",
    "NoUsableReferenceError",
]

FAMILIES = ("ellipse", "random", "point_to_point")

#: peak excursion (m) of random paths and radius of the biopsy-target ball about home
DEFAULT_RADIUS = 0.03
#: samples per second used to check that a reference stays usable
_CHECK_RATE = 50.0
_MAX_DRAWS = 50


class NoUsableReferenceError(ValueError):
    """No reference of the requested family stays inside the usable workspace."""


def _ramp(t: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk ramp 0 -> 1 over ``T`` and its rate: ``10 s^3 - 15 s^4 + 6 s^5``."""
    s = np.clip(t / T, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T


@dataclass(frozen=True)
class RandomSmooth(Trajectory):
    """``x = c + r(t) sum_k a_k (sin(w_k t + ph_k) - sin(ph_k))``, per axis, with ``r`` the
    minimum-jerk ramp over ``ramp`` s (so ``x(0) = c``, ``x_dot(0) = 0``).

    ``amplitudes``, ``omegas`` (rad/s) and ``phases`` (rad) are ``(K, 3)``; ``center`` m."""

    center: np.ndarray
    amplitudes: np.ndarray
    omegas: np.ndarray
    phases: np.ndarray
    ramp: float = 0.5
    duration: float = 2.0

    def __post_init__(self):
        shapes = {np.shape(self.amplitudes), np.shape(self.omegas), np.shape(self.phases)}
        if len(shapes) != 1 or len(next(iter(shapes))) != 2 or next(iter(shapes))[1] != 3:
            raise ValueError(f"amplitudes, omegas and phases must share a shape (K, 3), got "
                             f"{sorted(shapes)}")
        if not self.ramp > 0:
            raise ValueError(f"ramp must be positive, got {self.ramp!r}")
        for name in ("center", "amplitudes", "omegas", "phases"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))

    def _eval(self, t):
        r, r_dot = _ramp(t, self.ramp)
        arg = self.omegas[None] * t[:, None, None] + self.phases[None]  # (n, K, 3)
        f = np.sum(self.amplitudes * (np.sin(arg) - np.sin(self.phases)), axis=1)
        f_dot = np.sum(self.amplitudes * self.omegas * np.cos(arg), axis=1)
        return self.center + r[:, None] * f, r_dot[:, None] * f + r[:, None] * f_dot


def _start(params: FalconParams, start) -> np.ndarray:
    if start is None:
        return workspace.home_position(params)
    x = np.asarray(start, dtype=float)
    if x.shape != (3,) or not np.all(np.isfinite(x)):
        raise ValueError(f"start must be a finite point of shape (3,), got {start!r}")
    return x


def biopsy_targets(
    params: FalconParams,
    rng: np.random.Generator,
    n: int,
    *,
    radius: float = DEFAULT_RADIUS,
    min_separation: float = 0.01,
    center=None,
    usable=workspace.usable,
) -> np.ndarray:
    """``n`` biopsy targets ``(n, 3)`` m, uniform in the ball of ``radius`` about ``center``
    (default the workspace home),
    each usable (:func:`falcon_twin.workspace.usable`) and at least ``min_separation`` from the
    previous target (so every move is a real move). Raises :class:`NoUsableReferenceError`
    when the ball holds too few usable points. ``usable``: the test, ``workspace.usable`` or a
    function of the same signature (a compiled one)."""
    if not (isinstance(n, int | np.integer) and n >= 1):
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius!r}")
    home = _start(params, center)
    out: list[np.ndarray] = []
    last = home
    for _ in range(200):
        d = rng.normal(size=(64, 3))
        d *= (radius * rng.uniform(size=(64, 1)) ** (1 / 3)) / np.linalg.norm(d, axis=1,
                                                                              keepdims=True)
        cand = home + d
        ok = usable(params, cand, mode_sign=workspace.working_mode_sign(params))
        for p in cand[ok]:
            if np.linalg.norm(p - last) >= min_separation:
                out.append(p)
                last = p
                if len(out) == n:
                    return np.array(out)
    raise NoUsableReferenceError(
        f"found only {len(out)} of {n} usable biopsy targets within {radius * 1e3:.0f} mm of "
        f"home for parameters {params.name!r}: use a smaller radius"
    )


def ellipse_reference(
    params: FalconParams, rng: np.random.Generator, duration: float, *, start=None,
    lead_in: float = 0.5,
) -> Trajectory:
    """Fig 19 ellipse about the workspace home (thesis 6.2) at a random start phase, entered
    from ``start`` by a minimum-jerk lead-in of ``lead_in`` s."""
    phase = float(rng.uniform(0.0, 2 * math.pi))
    ellipse = thesis_ellipse(params, phase=phase, periods=1.0,
                             center=workspace.home_position(params))
    return with_lead_in(ellipse, _start(params, start), lead_in)


def random_smooth(
    params: FalconParams,
    rng: np.random.Generator,
    duration: float,
    *,
    start=None,
    radius: float = DEFAULT_RADIUS,
    components: int = 3,
    band: tuple[float, float] = (0.2, 1.5),
    ramp: float = 0.5,
) -> RandomSmooth:
    """A random smooth path about ``start``: ``components`` sinusoids per axis with frequencies
    uniform in ``band`` (Hz), random phases and amplitudes whose sum per axis is ``radius``
    (so each axis stays within ``2 radius`` of home)."""
    k = int(components)
    w = 2 * math.pi * rng.uniform(band[0], band[1], size=(k, 3))
    ph = rng.uniform(0.0, 2 * math.pi, size=(k, 3))
    a = rng.uniform(0.2, 1.0, size=(k, 3))
    a *= 0.5 * radius / a.sum(axis=0, keepdims=True)  # sin(.) - sin(ph) spans up to 2
    return RandomSmooth(_start(params, start), a, w, ph, ramp=ramp, duration=float(duration))


def point_to_point(
    params: FalconParams,
    rng: np.random.Generator,
    duration: float,
    *,
    start=None,
    radius: float = DEFAULT_RADIUS,
    move_time: float = 0.6,
    dwell: float = 0.3,
    usable=workspace.usable,
) -> Sequence:
    """Minimum-jerk moves from ``start`` through biopsy targets (:func:`biopsy_targets`), each
    taking ``move_time`` s and followed by a ``dwell`` s hold, enough of them to fill
    ``duration``; the last target is then held."""
    n = max(1, int(math.ceil(duration / (move_time + dwell))))
    start = _start(params, start)
    targets = biopsy_targets(params, rng, n, radius=radius, center=start, usable=usable)
    pieces: list[Trajectory] = []
    for p in targets:
        pieces += [MinimumJerk(start, p, move_time), Dwell(p, dwell)]
        start = p
    pieces.append(Dwell(start))
    return Sequence(tuple(pieces))


_MAKERS = {"ellipse": ellipse_reference, "random": random_smooth,
           "point_to_point": point_to_point}


def make_reference(
    family: str, params: FalconParams, rng: np.random.Generator, duration: float, *,
    usable=workspace.usable, **kwargs
) -> Trajectory:
    """A reference of ``family`` (one of :data:`FAMILIES`) for ``duration`` s, drawn from
    ``rng`` and redrawn until every sample (50 per second) is usable (``usable``: the test,
    ``workspace.usable`` or a function of the same signature)."""
    if family not in _MAKERS:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be positive and finite, got {duration!r}")
    t = np.linspace(0.0, duration, max(2, int(duration * _CHECK_RATE) + 1))
    sign = workspace.working_mode_sign(params)
    if family == "point_to_point":
        kwargs = {**kwargs, "usable": usable}
    for _ in range(_MAX_DRAWS):
        traj = _MAKERS[family](params, rng, duration, **kwargs)
        x, _ = traj(t)
        if np.all(usable(params, x, mode_sign=sign)):
            return traj
    raise NoUsableReferenceError(
        f"no {family!r} reference of {duration} s stayed in the usable workspace of "
        f"{params.name!r} in {_MAX_DRAWS} draws"
    )

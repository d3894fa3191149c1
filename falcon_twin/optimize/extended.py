"""Eq 44 at points near a parallel singularity, in extended precision (mpmath).

Near ``det A_r = 0`` rounding moves ``w = |B_1 B_2 B_3| / |det A_r|`` by about
``eps / |det A_r|`` of itself, whatever float64 implementation computes it. The kernel
(:mod:`falcon_twin.optimize.kernel`) therefore recomputes the points that dominate a set's
rounding error with :data:`DIGITS` decimal digits: :func:`eq44` runs the Python source of the
kernel's own leg functions (:func:`~falcon_twin.optimize.legs.three_legs`) on mpmath numbers, so the
formulas are the kernel's, only the arithmetic is wider. The inputs (cloud points, lengths,
``z``, ``c``, ``s``, ``phi``) are taken as the exact values of their float64 numbers: the
shift ``p_w + z`` and ``cos phi``, ``sin phi`` are formed in extended precision too.
"""

from __future__ import annotations

import functools
import types

import mpmath
import numpy as np

from falcon_twin.optimize import legs

__all__ = ["DIGITS", "eq44"]

#: decimal digits of the extended evaluation (float64 carries about 16)
DIGITS = 40


def _on_mpmath(fn, **functions):
    # The numba function's Python source with ``math.sqrt`` taken from mpmath and the
    # functions it calls (``functions``) replaced by their mpmath versions. Nothing else may
    # be looked up, which is checked here so that a later edit cannot silently drop back to
    # float64.
    code = fn.py_func.__code__
    known = {"math": types.SimpleNamespace(sqrt=mpmath.sqrt), **functions}
    if not set(code.co_names) <= {"sqrt", *known}:
        raise ImportError(f"{fn.py_func.__name__} uses {sorted(code.co_names)}: the extended "
                          f"path provides {sorted(known)} and math.sqrt only")
    return types.FunctionType(code, known, fn.py_func.__name__)


_three_legs = _on_mpmath(
    legs.three_legs, leg_z_free=_on_mpmath(legs.leg_z_free),
    three_rows=_on_mpmath(legs.three_rows, leg_rows=_on_mpmath(legs.leg_rows)))


@functools.lru_cache(maxsize=8)
def _cos_sin(phi: tuple[float, ...], digits: int):
    with mpmath.workdps(digits):
        return ([mpmath.cos(mpmath.mpf(p)) for p in phi],
                [mpmath.sin(mpmath.mpf(p)) for p in phi])


def eq44(design, z: float, points, c: float, s: float, phi) -> np.ndarray:
    """Eq 44, ``|det J| = |B_1 B_2 B_3| / |det A_r|``, at ``points (N, 3)`` (metres) of one
    design ``[a, b, d, r, pv0]`` shifted by ``z`` (Algorithm 1 line 9), evaluated with
    :data:`DIGITS` digits and rounded to float64. The points must be reached (every leg
    closes); reachability and joint ranges are the caller's float64 decisions."""
    mpf = mpmath.mpf
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    out = np.empty(len(points))
    with mpmath.workdps(DIGITS):
        a, b, d, r, pv0 = (mpf(float(v)) for v in design)
        c, s, zk = mpf(float(c)), mpf(float(s)), mpf(float(z))
        cp, sp = _cos_sin(tuple(float(p) for p in phi), DIGITS)
        inv2a, invb, d2 = 1 / (2 * a), 1 / b, 2 * d
        for n, (x, y, zp) in enumerate(points):
            # the joint-range tests packed as always true: only the rows are used here
            (_, det, _, _, _, _, _, _, _, _, _, B0, B1, B2, _, _, _) = _three_legs(
                mpf(float(x)), mpf(float(y)), mpf(float(zp)) + zk,  # line 9
                a, inv2a, b, d2, r, pv0, invb, c, s, -2, 2, 1, 0, -2, 1, 0, -2, *cp, *sp)
            out[n] = float(abs(B0 * B1 * B2 / det))  # eq 44 = |det J|, J = A_r^-1 B
    return out

"""An independent implementation of Algorithm 1 (thesis section 4.3), for the tests only.

Written from the thesis text, sharing no code with :mod:`falcon_twin.optimize` (the kernel)
or :mod:`falcon_twin.kinematics` (the numpy reference): plain Python on floats and the
``math`` module. The same source runs as plain Python (small grids) and, compiled by
``numba.njit``, on whole grids (:data:`algorithm1_sums_fast`); the compiler does not change
the algorithm, and a test checks that both agree.

Per parameter set ``[a, b, d, r, pv0, z]`` (eq 45) and cloud point:

* line 9: ``p_z + z`` on a copy of the point (the printed line shifts the cloud in place, so
  the shifts would pile up from one ``z`` to the next);
* eq 8: the point in the frame of leg ``i``; eq 9: ``th3 = arccos((p_v - s) / b)``, which
  exists only when the argument lies in [-1, 1];
* eqs 10-12: the quadratic in ``t = tan(th1 / 2)``; the printed ``l2`` has ``p_v`` where
  ``p_u`` belongs (as printed most points would have no solution), corrected here; the ``-``
  root (the knee-outward assembly of the Falcon); no real root: the leg cannot reach the
  point. The root is taken in the form that avoids cancelling digits (the two forms of the
  quadratic formula are equal);
* eq 10: ``sin th1`` and ``cos th1`` from ``t``; eq 13 for ``th2``, with the quadrant of
  ``atan2`` (plain ``arctan`` puts most knees in the wrong half plane);
* eqs 24-27: the rows of ``A_r`` and ``B_i``; eq 21: ``J = A_r^-1 B``; eq 44:
  ``w = sqrt(det(J J^T))``, which for the square ``J`` is ``|det J| = |B_1 B_2 B_3| /
  |det A_r|`` (the determinant of a product); forming ``J J^T`` first would square the
  condition number and lose the digits the tests compare;
* line 11: a point counts when every leg has its solution (the thesis states no joint ranges),
  or, with ``limits``, when also ``th1``, ``th2 - th1`` (wrapped to [-pi, pi)) and ``th3``
  lie in the given ranges (radians).

:func:`algorithm1_sums` returns per set the points reached, the sum of ``w`` over them (the
cost is sum / reached, Algorithm 1 line 16) and the sum of ``w / |det A_r|`` over them: the
rounding of any implementation moves a point's ``w`` by about ``1e-16 / |det A_r|`` of itself
(``det A_r`` is a sum of products of unit-length rows), so this sum sizes the cost difference
two correct implementations can show near a parallel singularity.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange


def algorithm1_sums(X, Y, Z, designs, zs, c, s, phis, limits, ranges, reached, sum_w,
                    sum_cond, point_w, point_cond):
    """Algorithm 1 lines 8-15 for every set.

    ``X, Y, Z (N,)`` the cloud (m, base frame); ``designs (n, 5)`` rows ``[a, b, d, r, pv0]``
    (m); ``zs (n_z,)`` shifts (m); ``c, s`` (m) and ``phis (3,)`` (rad) fixed; ``limits``
    bool and ``ranges (3, 2)`` rad for ``th1``, ``th2 - th1``, ``th3``. Writes ``reached``
    ``(n, n_z)`` int64, ``sum_w`` and ``sum_cond`` ``(n, n_z)`` float64, and, when
    ``point_w`` and ``point_cond`` are ``(n, n_z, N)`` (not empty), each reached point's
    ``w`` and ``w / |det A_r|`` (0 where it is not reached).
    """
    record = point_w.shape[0] > 0
    npts = X.shape[0]
    nz = zs.shape[0]
    for k in prange(designs.shape[0]):
        a = designs[k, 0]
        b = designs[k, 1]
        d = designs[k, 2]
        r = designs[k, 3]
        pv0 = designs[k, 4]
        pu = np.empty(3)
        c3 = np.empty(3)
        s3 = np.empty(3)
        K = np.empty(3)
        th3 = np.empty(3)
        A = np.empty((3, 3))
        B = np.empty(3)
        cph = np.empty(3)
        sph = np.empty(3)
        for i in range(3):
            cph[i] = math.cos(phis[i])
            sph[i] = math.sin(phis[i])
        for iz in range(nz):
            reached[k, iz] = 0
            sum_w[k, iz] = 0.0
            sum_cond[k, iz] = 0.0
        for j in range(npts):
            x = X[j]
            y = Y[j]
            ok3 = True
            for i in range(3):
                cphi = cph[i]
                sphi = sph[i]
                pu[i] = cphi * x + sphi * y - r  # eq 8
                pv = -sphi * x + cphi * y + pv0  # eq 8
                arg = (pv - s) / b  # eq 9
                if arg < -1.0 or arg > 1.0:
                    ok3 = False
                    break
                c3[i] = arg  # cos(th3), eq 9
                s3[i] = math.sqrt(1.0 - arg * arg)  # sin(th3) >= 0: th3 = arccos(.) in [0, pi]
                K[i] = 2.0 * d + b * s3[i]  # the 2d + b sin(th3) of eqs 5, 7, 11
                if limits:
                    th3[i] = math.acos(arg)  # eq 9
                    if not (ranges[2, 0] <= th3[i] <= ranges[2, 1]):
                        ok3 = False
                        break
            if not ok3:
                continue  # th3 does not depend on z: no shift reaches this point
            for iz in range(nz):
                pw = Z[j] + zs[iz]  # line 9, on a copy
                ok = True
                for i in range(3):
                    u = pu[i]
                    l0 = (pw * pw + u * u + 2.0 * c * u - K[i] * K[i] - 2.0 * a * u
                          + (a - c) ** 2)  # eq 11
                    l1 = -4.0 * a * pw  # eq 11
                    l2 = (pw * pw + u * u + 2.0 * c * u - K[i] * K[i] + 2.0 * a * u
                          + (a + c) ** 2)  # eq 11, p_u where p_v is printed
                    disc = l1 * l1 - 4.0 * l2 * l0
                    if disc < 0.0:
                        ok = False
                        break
                    sq = math.sqrt(disc)
                    # eq 12, '-' root: (-l1 - sq) / (2 l2) = 2 l0 / (-l1 + sq)
                    if l1 > 0.0:
                        if l2 == 0.0:
                            ok = False  # th1 = +-pi exactly: leave it out (measure zero)
                            break
                        t = (-l1 - sq) / (2.0 * l2)
                    else:
                        den = -l1 + sq
                        if den == 0.0:
                            ok = False
                            break
                        t = 2.0 * l0 / den
                    s1 = 2.0 * t / (1.0 + t * t)  # eq 10
                    c1 = (1.0 - t * t) / (1.0 + t * t)  # eq 10
                    U = u - a * c1 + c  # eq 13, denominator
                    W = pw - a * s1  # eq 13, numerator
                    n = math.sqrt(U * U + W * W)  # = K (the leg triangle)
                    c2 = U / n  # th2 = atan2(W, U), eq 13 with the quadrant
                    s2 = W / n
                    if limits:
                        th1 = 2.0 * math.atan(t)  # eq 12
                        th2 = math.atan2(W, U)  # eq 13
                        rel = (th2 - th1 + math.pi) % (2.0 * math.pi) - math.pi
                        if not (ranges[0, 0] <= th1 <= ranges[0, 1]
                                and ranges[1, 0] <= rel <= ranges[1, 1]):
                            ok = False
                            break
                    cphi = cph[i]
                    sphi = sph[i]
                    A[i, 0] = c2 * s3[i] * cphi - c3[i] * sphi  # eq 24
                    A[i, 1] = c2 * s3[i] * sphi + c3[i] * cphi  # eq 25
                    A[i, 2] = s2 * s3[i]  # eq 26
                    B[i] = a * (s2 * c1 - c2 * s1) * s3[i]  # eq 27, sin(th2 - th1)
                if not ok:
                    continue
                detA = (A[0, 0] * A[1, 1] * A[2, 2] + A[0, 1] * A[1, 2] * A[2, 0]
                        + A[0, 2] * A[1, 0] * A[2, 1] - A[0, 2] * A[1, 1] * A[2, 0]
                        - A[0, 0] * A[1, 2] * A[2, 1] - A[0, 1] * A[1, 0] * A[2, 2])
                w = abs(B[0] * B[1] * B[2]) / abs(detA)  # eq 44 = |det J|, J = A_r^-1 B
                reached[k, iz] += 1  # line 12
                sum_w[k, iz] += w  # line 13
                sum_cond[k, iz] += w / abs(detA)
                if record:
                    point_w[k, iz, j] = w
                    point_cond[k, iz, j] = w / abs(detA)


#: the same function compiled (numba, threads over the parameter sets)
algorithm1_sums_fast = numba.njit(parallel=True, cache=True)(algorithm1_sums)


def point_w_extended(params, design, z, xyz, digits=40):
    """Eq 44 at reached points ``xyz (M, 3)`` of one design ``[a, b, d, r, pv0]`` and shift
    ``z`` with ``digits`` decimal digits (mpmath), rounded to float64: the steps of
    :func:`algorithm1_sums` (the ``-`` root of eq 12 in the plain form, eq 13 with the
    quadrant), every input taken as the exact value of its float64 number."""
    import mpmath

    out = np.empty(len(xyz))
    with mpmath.workdps(digits):
        mpf = mpmath.mpf
        a, b, d, r, pv0 = (mpf(float(v)) for v in design)
        c, s = mpf(float(params.c)), mpf(float(params.s))
        phis = [mpf(float(p)) for p in params.phi]
        for n, (x, y, pz) in enumerate(np.asarray(xyz, dtype=float)):
            x, y = mpf(float(x)), mpf(float(y))
            pw = mpf(float(pz)) + mpf(float(z))  # line 9
            A = mpmath.matrix(3, 3)
            B = []
            for i, phi in enumerate(phis):
                pu = mpmath.cos(phi) * x + mpmath.sin(phi) * y - r  # eq 8
                pv = -mpmath.sin(phi) * x + mpmath.cos(phi) * y + pv0  # eq 8
                c3 = (pv - s) / b  # eq 9
                s3 = mpmath.sqrt(1 - c3 * c3)
                K = 2 * d + b * s3
                l0 = pw * pw + pu * pu + 2 * c * pu - K * K - 2 * a * pu + (a - c) ** 2  # eq 11
                l1 = -4 * a * pw  # eq 11
                l2 = pw * pw + pu * pu + 2 * c * pu - K * K + 2 * a * pu + (a + c) ** 2
                t = (-l1 - mpmath.sqrt(l1 * l1 - 4 * l2 * l0)) / (2 * l2)  # eq 12, '-' root
                th1 = 2 * mpmath.atan(t)
                th2 = mpmath.atan2(pw - a * mpmath.sin(th1), pu - a * mpmath.cos(th1) + c)
                A[i, 0] = mpmath.cos(th2) * s3 * mpmath.cos(phi) - c3 * mpmath.sin(phi)  # 24
                A[i, 1] = mpmath.cos(th2) * s3 * mpmath.sin(phi) + c3 * mpmath.cos(phi)  # 25
                A[i, 2] = mpmath.sin(th2) * s3  # eq 26
                B.append(a * mpmath.sin(th2 - th1) * s3)  # eq 27
            out[n] = float(abs(B[0] * B[1] * B[2] / mpmath.det(A)))  # eq 44 = |det J|
    return out


def evaluate(params, cloud_xyz, designs, zs, *, joint_limits=False, fast=True,
             refine_tol=None):
    """Run :func:`algorithm1_sums` with the fixed part (``c, s, phi`` and, with
    ``joint_limits``, the joint ranges) of ``params``; ``designs (n, 5)`` and ``zs (n_z,)``
    metres. Returns ``(reached, sum_w, sum_cond)``, each ``(n, n_z)``.

    ``refine_tol``: where ``eps * sum_cond / sum_w`` (the estimated relative rounding error
    of ``sum_w``) exceeds it, every reached point with ``w / |det A_r|`` above
    ``refine_tol sum_w / (eps n_reached)`` is recomputed by :func:`point_w_extended`; the
    points left then keep less than ``refine_tol``, and ``sum_cond`` sums over them only.
    """
    xyz = np.asarray(cloud_xyz, dtype=float)
    designs = np.ascontiguousarray(designs, dtype=float)
    zs = np.ascontiguousarray(zs, dtype=float)
    n, nz = len(designs), len(zs)
    reached = np.zeros((n, nz), np.int64)
    sum_w = np.zeros((n, nz))
    sum_cond = np.zeros((n, nz))
    ranges = np.array([params.theta1_range, params.theta2_rel_range, params.theta3_range],
                      dtype=float)
    fn = algorithm1_sums_fast if fast else algorithm1_sums
    cols = [np.ascontiguousarray(xyz[:, i]) for i in range(3)]
    fixed = (float(params.c), float(params.s), np.asarray(params.phi, dtype=float),
             bool(joint_limits), ranges)
    none = np.zeros((0, 0, 0))
    fn(*cols, designs, zs, *fixed, reached, sum_w, sum_cond, none, none)
    if refine_tol is None:
        return reached, sum_w, sum_cond
    eps = np.finfo(float).eps
    for iz in range(nz):
        ks = np.flatnonzero((reached[:, iz] > 0) & ~(eps * sum_cond[:, iz]
                                                      <= refine_tol * sum_w[:, iz]))
        if ks.size == 0:
            continue
        m = ks.size
        r1, w1, c1 = np.zeros((m, 1), np.int64), np.zeros((m, 1)), np.zeros((m, 1))
        pw, pc = np.zeros((m, 1, len(xyz))), np.zeros((m, 1, len(xyz)))
        fn(*cols, designs[ks], zs[iz:iz + 1], *fixed, r1, w1, c1, pw, pc)
        assert np.array_equal(r1[:, 0], reached[ks, iz])
        for row, k in enumerate(ks):
            w, cond = pw[row, 0], pc[row, 0]
            limit = refine_tol * w.sum() / (eps * reached[k, iz])
            sel = np.flatnonzero(~(cond <= limit))
            w[sel] = point_w_extended(params, designs[k], zs[iz], xyz[sel])
            cond[sel] = 0.0
            sum_w[k, iz] = w.sum()
            sum_cond[k, iz] = cond.sum()
    return reached, sum_w, sum_cond

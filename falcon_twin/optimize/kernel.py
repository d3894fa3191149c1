"""The fast path of Algorithm 1: a trig-free float64 numba kernel (tested against
:mod:`falcon_twin.optimize.reference`, a plain numpy implementation on
:mod:`falcon_twin.kinematics`).

For each design ``(a, b, d, r, pv0)`` and each shift ``z`` the kernel runs, per cloud point,
the inverse geometric model (eqs 8-13 with ERRATA E1-E3, the closed form of E3), the joint
limit tests, the constraint matrices (eqs 24-27) and the manipulability (eq 44, ERRATA E9),
without a trigonometric call: angles are carried as (cos, sin) pairs.

* ``th3``: ``cos th3 = (p_v - s)/b`` (eq 9), ``sin th3 = sqrt(1 - cos^2)`` (th3 in [0, pi]).
* ``th1 = atan2(p_w, X) - arccos(g)`` (ERRATA E3), ``X = p_u + c``, ``rho^2 = X^2 + p_w^2``:
  with ``h = rho g = (rho^2 + a^2 - K^2) / (2a)``, ``|g| <= 1`` exactly when
  ``rho^2 - h^2 >= 0`` (and ``rho > 0``), and
  ``rho^2 cos th1 = X h + p_w sqrt(rho^2 - h^2)``, ``rho^2 sin th1 = p_w h - X sqrt(.)``
  (one square root per leg, no division).
* ``th2 = atan2(W, U)`` (eq 13, ERRATA E2), ``U = X - a cos th1``, ``W = p_w - a sin th1``:
  ``hypot(U, W) = K = 2d + b sin th3`` (the triangle of E3), so ``cos th2 = U/K``.
* Row ``i`` of ``A_r`` and ``B_i`` are formed multiplied by ``lam_i = K rho^4 > 0``, which
  removes every division from the leg: ``J = A_r^-1 B``, ``w`` and the sign of ``det A_r`` do not
  change, and ``|det A_r| = |det(scaled)| / (lam_1 lam_2 lam_3)``.
* ``w = sqrt(det(J J^T)) = |det J| = |B_1 B_2 B_3| / |det A_r|`` (eq 44, ``J = A_r^-1 B``): one
  division per point and shift.
* A joint range ``[lo, hi]`` inside ``[-pi, pi]`` of an angle ``t`` wrapped like the reference
  (``th1`` to (-pi, pi], ``th2 - th1`` to [-pi, pi)) holds exactly when
  ``cos(t - mid) >= cos(half)`` (``mid``, ``half``: the range's centre and half width), one
  dot product of (cos, sin) pairs. For ``th3`` in [0, pi]: ``cos hi <= cos th3 <= cos lo``.

Joint ranges are optional (``joint_limits``): without them (the faithful mode) the range
tests are packed as always true (:data:`NO_LIMITS`) and a point counts when the arccos
arguments of every leg lie in [-1, 1].

Layout: designs that differ only in ``a`` form a group, and groups run in parallel
(``prange``); points are processed in blocks of :data:`BLOCK`, points whose ``th3`` fails for
some leg are dropped first, the z-independent leg quantities (eqs 8-9, ``K``) are computed once
per block and group and reused for every ``a`` and ``z``. Per ``a`` and point, the band of
``p_w^2`` where every leg's crank triangle can close (``(K - a)^2 <= rho^2 <= (K + a)^2``) is
computed once; per ``z`` the points inside that band (widened by a relative 1e-9, so no
point the exact test accepts is lost) are counted: none, the block is skipped; fewer than
:data:`GATHER_BELOW` of the block, they are gathered into contiguous buffers; else the loop
runs over the whole block. Either way the same arithmetic runs on the same points and the
sums run over the block in the same order, so the results do not depend on the path taken.
The loop over points is branch-free so that LLVM vectorises it (``error_model="numpy"``
removes the division-by-zero checks that would block it). Sums use four fixed accumulators,
so a design's result does not depend on the thread count, on the chunking or on the worker
that runs it (the Dask mode relies on this). No fast-math: reachability is decided on the
arccos arguments (here ``rho^2 - h^2``), never on NaN (ERRATA E3).

Agreement with the reference: the same mathematics with different rounding
(``sqrt(1 - c^2)`` against ``sin(arccos c)``, ``rho^2 - h^2 >= 0`` against ``|g| <= 1``, a cosine
test against an angle test), so a decision can differ only for a point within about 1e-15
(relative) of a reachability or joint-limit boundary; the tests find identical counts on
whole grids. Costs agree to 1e-9 relative except where a point lies almost on a parallel
singularity: ``w`` there has a condition number near ``1 / |det A_r|`` in any float64
implementation (at ``|det A_r| = 1e-5`` two differ by ~1e-10; the faithful Table 2 winner
has a point at 4e-9, where float64 fixes only about 8 digits of its ``w``).

Near-singular sets in extended precision: per point the kernel also sums ``w / |det A_r|``
(:attr:`GridOutput.sum_w_cond`), so ``eps * sum_w_cond / sum_w`` estimates a set's relative
rounding error. Where it exceeds :data:`REFINE_TOL` (1e-11), the set's points are evaluated
again one by one (the same expressions), and those of largest ``w / |det A_r|`` are
recomputed with 40 digits (:mod:`falcon_twin.optimize.extended`, the same leg functions on
mpmath numbers) until the float64 points left are within it.

Well-posed quantities (``wellposed=True``): the sign of ``det A_r`` against the design's
working mode, ``|det A_r| >= det_margin``, and ``1/cond(J)`` from the largest eigenvalues of
``J^T J`` and of ``J^-1 J^-T`` (``J^-1 = B^-1 A_r``, eq 29) by the closed form for symmetric 3x3
matrices (one ``acos`` and one ``cos`` each, the only trigonometry), in a second, scalar pass
over the (design, z) pairs that can meet the coverage constraint.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from falcon_twin.optimize import extended
from falcon_twin.optimize.legs import leg_z_free, three_legs, three_rows
from falcon_twin.params import FalconParams

__all__ = ["KernelConstants", "GridOutput", "NO_LIMITS", "REFINE_TOL", "kernel_constants",
           "evaluate_designs", "mode_signs", "set_threads"]

# Axis sampling that picks a design's working assembly mode; the same rule as
# falcon_twin.workspace.home_position: the sign of det A_r at the within-limits point of the
# largest |det A_r| among 801 points z in [1e-4, 2 (a + b + 2d)] on the axis.
MODE_AXIS_SAMPLES = 801


class KernelConstants(NamedTuple):
    """The fixed part of a design (the preset's c, s, phi and joint limits), as the kernel
    needs it: ``consts`` ``(12,)`` float64."""

    consts: np.ndarray


class GridOutput(NamedTuple):
    """Per design and shift, arrays ``(n_designs, n_z)``.

    ``reached``: points with an IGM solution for every leg (Algorithm 1 line 11), inside
    every joint range when the joint limits are on.
    ``sum_w``: sum of eq 44 over them. ``good``: reached points in the working assembly mode
    with ``|det A_r| >= det_margin`` (well-posed mode only, else 0). ``sum_w_good`` and
    ``sum_inv_cond``: sums of eq 44 and of ``1/cond(J)`` over good points. ``min_abs_det``:
    the smallest ``|det A_r|`` over reached points (inf when none; well-posed mode only).
    ``sum_w_cond``: sum of ``w / |det A_r|`` over the reached points whose ``w`` is float64
    (not recomputed in extended precision): ``eps * sum_w_cond / sum_w`` estimates the
    relative rounding error left in ``sum_w`` (at most :data:`REFINE_TOL` after
    :func:`evaluate_designs`).
    """

    reached: np.ndarray
    sum_w: np.ndarray
    good: np.ndarray
    sum_w_good: np.ndarray
    sum_inv_cond: np.ndarray
    min_abs_det: np.ndarray
    sum_w_cond: np.ndarray


def _arc(rng: tuple[float, float], name: str) -> tuple[float, float, float, float]:
    lo, hi = rng
    if lo <= -math.pi and hi >= math.pi:
        return 1.0, 0.0, -2.0, 0.0  # unlimited: cos(...) >= -2 always holds
    if lo < -math.pi or hi > math.pi:
        raise ValueError(
            f"{name} = ({math.degrees(lo):.3f}, {math.degrees(hi):.3f}) deg: the fast kernel "
            "needs a joint range inside [-180, 180] deg"
        )
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return math.cos(mid), math.sin(mid), math.cos(half), 1.0


#: the joint "ranges" of the faithful mode: none (th1 and th2 - th1 anywhere on the circle,
#: th3 anywhere in [0, pi], the range of eq 9's arccos), so a point counts when the inverse
#: model exists for every leg (Algorithm 1 line 11; the thesis states no joint ranges)
NO_LIMITS = ((-math.pi, math.pi), (-math.pi, math.pi), (0.0, math.pi))


def kernel_constants(params: FalconParams, *, joint_limits: bool = True) -> KernelConstants:
    """Pack the parameters that Algorithm 1 keeps fixed (c, s, phi, joint limits).

    ``joint_limits=False`` packs :data:`NO_LIMITS` instead of the ranges of ``params``."""
    r1, r2, r3 = ((params.theta1_range, params.theta2_rel_range, params.theta3_range)
                  if joint_limits else NO_LIMITS)
    cm1, sm1, ch1, _ = _arc(r1, "theta1_range")
    cm2, sm2, ch2, _ = _arc(r2, "theta2_rel_range")
    lo3, hi3 = r3
    phi = np.asarray(params.phi)
    consts = np.array([
        params.c, params.s,
        cm1, sm1, ch1, cm2, sm2, ch2,
        math.cos(hi3), math.cos(lo3),
        0.0, 0.0,
    ])
    return KernelConstants(np.concatenate([consts, np.cos(phi), np.sin(phi)]))


@njit(cache=True, inline="always", error_model="numpy")
def _lam_max(m00, m01, m02, m11, m12, m22):
    # Largest eigenvalue of a symmetric 3x3 matrix (closed form, Smith 1961). Scalar form
    # (the designer's kernels use it); _cond_kernel runs the same steps as _smith/_cos_third.
    p1 = m01 * m01 + m02 * m02 + m12 * m12
    q = (m00 + m11 + m22) / 3.0
    if p1 == 0.0:
        return max(m00, max(m11, m22))
    d0, d1, d2 = m00 - q, m11 - q, m22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1) / 6.0)
    if p == 0.0:
        return q
    ip = 1.0 / p
    b00, b11, b22 = d0 * ip, d1 * ip, d2 * ip
    b01, b02, b12 = m01 * ip, m02 * ip, m12 * ip
    det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
           + b02 * (b01 * b12 - b11 * b02))
    r = 0.5 * det
    if r <= -1.0:
        phi = math.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi)


@njit(cache=True, inline="always", error_model="numpy")
def _sum4(buf):
    # Deterministic sum with four accumulators (fixed order for any thread count).
    n = buf.shape[0]
    s0 = s1 = s2 = s3 = 0.0
    m = n - n % 4
    for j in range(0, m, 4):
        s0 += buf[j]
        s1 += buf[j + 1]
        s2 += buf[j + 2]
        s3 += buf[j + 3]
    for j in range(m, n):
        s0 += buf[j]
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, inline="always", error_model="numpy")
def _min4(buf):
    n = buf.shape[0]
    m0 = m1 = m2 = m3 = np.inf
    m = n - n % 4
    for j in range(0, m, 4):
        m0 = min(m0, buf[j])
        m1 = min(m1, buf[j + 1])
        m2 = min(m2, buf[j + 2])
        m3 = min(m3, buf[j + 3])
    for j in range(m, n):
        m0 = min(m0, buf[j])
    return min(min(m0, m1), min(m2, m3))


@njit(cache=True, inline="always", error_model="numpy")
def _unpack(consts):
    return (consts[0], consts[1], consts[2], consts[3], consts[4], consts[5], consts[6],
            consts[7], consts[8], consts[9], consts[12], consts[13], consts[14], consts[15],
            consts[16], consts[17])


#: points per block: the block's leg data (15 arrays) stays in the L1/L2 cache for all a, z
BLOCK = 256


#: gather the early-exit candidates only when they are fewer than this fraction of a block's
#: points; otherwise the loop runs over the whole block (copying costs more than it saves)
GATHER_BELOW = 0.4


@njit(cache=True, error_model="numpy")
def _faithful_loop(n, X0, X1, X2, C0, C1, C2, S0, S1, S2, K0, K1, K2, Q0, Q1, Q2, Zs, zk,
                   a, inv2a, cp0, cp1, cp2, sp0, sp1, sp2, cm1, sm1, ch1, cm2, sm2, ch2,
                   out_w, out_e):
    # Algorithm 1 lines 9-13 for points 0..n-1 of the given leg data; branch-free.
    cb = 0
    for t in range(n):
        pw = Zs[t] + zk  # Algorithm 1 line 9, on a copy (ERRATA E12)
        # Algorithm 1 line 11 (ok) and det A_r (eqs 22-26)
        (ok, det, _, _, _, _, _, _, _, _, _, B0, B1, B2, L0, L1, L2) = three_rows(
            X0[t], X1[t], X2[t], C0[t], C1[t], C2[t], S0[t], S1[t], S2[t], K0[t], K1[t], K2[t],
            Q0[t], Q1[t], Q2[t], pw, a, inv2a, cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0,
            sp1, sp2)
        w = abs(B0 * B1 * B2 / det)  # eq 44 = |det J|, J = A_r^-1 B
        out_w[t] = w if ok else 0.0
        out_e[t] = w * (L0 * L1 * L2) / abs(det) if ok else 0.0  # w / |det A_r|
        cb += ok
    return cb


@njit(cache=True, error_model="numpy")
def _wellposed_loop(n, X0, X1, X2, C0, C1, C2, S0, S1, S2, K0, K1, K2, Q0, Q1, Q2, Zs, zk,
                    a, inv2a, cp0, cp1, cp2, sp0, sp1, sp2, cm1, sm1, ch1, cm2, sm2, ch2,
                    mode, det_margin, out_w, out_e, out_wg, out_det):
    # _faithful_loop plus the working mode, the det margin and |det A_r|; branch-free.
    cb = 0
    gb = 0
    for t in range(n):
        pw = Zs[t] + zk  # Algorithm 1 line 9, on a copy (ERRATA E12)
        # Algorithm 1 line 11 (ok) and det A_r (eqs 22-26)
        (ok, det, _, _, _, _, _, _, _, _, _, B0, B1, B2, L0, L1, L2) = three_rows(
            X0[t], X1[t], X2[t], C0[t], C1[t], C2[t], S0[t], S1[t], S2[t], K0[t], K1[t], K2[t],
            Q0[t], Q1[t], Q2[t], pw, a, inv2a, cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0,
            sp1, sp2)
        w = abs(B0 * B1 * B2 / det)  # eq 44 = |det J|, J = A_r^-1 B
        out_w[t] = w if ok else 0.0
        out_e[t] = w * (L0 * L1 * L2) / abs(det) if ok else 0.0  # w / |det A_r|
        cb += ok
        adet = abs(det)  # |det A_r| times lam_0 lam_1 lam_2
        sc = L0 * L1 * L2
        gd = ok & (det * mode > 0.0) & (adet >= det_margin * sc)
        gb += gd
        out_wg[t] = w if gd else 0.0
        out_det[t] = adet / sc if ok else np.inf
    return cb, gb


@njit(cache=True, parallel=True, error_model="numpy")
def _kernel(X, Y, Z, designs, starts, zs, consts, modes, det_margin, wellposed,
            reached, sum_w, good, sum_w_good, min_det, sum_w_cond):
    # Designs starts[g] .. starts[g+1]-1 share b, d, r, pv0 (only a differs): their
    # z-independent leg data is computed once per block of points.
    n_grp = starts.shape[0] - 1
    nz = zs.shape[1]
    npts = X.shape[0]
    (c, s, cm1, sm1, ch1, cm2, sm2, ch2, c3min, c3max,
     cp0, cp1, cp2, sp0, sp1, sp2) = _unpack(consts)
    for g in prange(n_grp):
        k0 = starts[g]
        k1 = starts[g + 1]
        nk = k1 - k0
        b = designs[k0, 1]
        d2 = 2.0 * designs[k0, 2]
        r = designs[k0, 3]
        pv0 = designs[k0, 4]
        invb = 1.0 / b
        idx = np.empty(BLOCK, dtype=np.int64)
        X0, X1, X2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        C0, C1, C2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        S0, S1, S2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        Kl0, Kl1, Kl2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        Q0, Q1, Q2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        Zc = np.empty(BLOCK)
        bw = np.empty(BLOCK)
        be = np.empty(BLOCK)
        bwg = np.empty(BLOCK)
        bdet = np.empty(BLOCK)
        Lq = np.empty(BLOCK)
        Hq = np.empty(BLOCK)
        cidx = np.empty(BLOCK, dtype=np.int64)
        gZ, gw, gwg = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        ge = np.empty(BLOCK)
        gX0, gX1, gX2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        gC0, gC1, gC2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        gS0, gS1, gS2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        gK0, gK1, gK2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        gQ0, gQ1, gQ2 = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        cnt = np.zeros((nk, nz), dtype=np.int64)
        gcnt = np.zeros((nk, nz), dtype=np.int64)
        sw = np.zeros((nk, nz))
        se = np.zeros((nk, nz))
        swg = np.zeros((nk, nz))
        mdet = np.full((nk, nz), np.inf)
        for j0 in range(0, npts, BLOCK):
            nb = min(BLOCK, npts - j0)
            # Points whose th3 is admissible for every leg (eq 9 and theta3_range; z-free).
            m = 0
            for i in range(nb):
                x = X[j0 + i]
                y = Y[j0 + i]
                c30 = (-sp0 * x + cp0 * y + pv0 - s) * invb
                c31 = (-sp1 * x + cp1 * y + pv0 - s) * invb
                c32 = (-sp2 * x + cp2 * y + pv0 - s) * invb
                ok = ((c30 >= c3min) & (c30 <= c3max) & (c31 >= c3min) & (c31 <= c3max)
                      & (c32 >= c3min) & (c32 <= c3max))
                idx[m] = j0 + i
                m += ok
            if m == 0:
                continue
            for i in range(m):
                jj = idx[i]
                x = X[jj]
                y = Y[jj]
                Zc[i] = Z[jj]
                _, X0[i], C0[i], S0[i], Kl0[i], Q0[i] = leg_z_free(
                    x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp0, sp0)
                _, X1[i], C1[i], S1[i], Kl1[i], Q1[i] = leg_z_free(
                    x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp1, sp1)
                _, X2[i], C2[i], S2[i], Kl2[i], Q2[i] = leg_z_free(
                    x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp2, sp2)
            for kk in range(nk):
                k = k0 + kk
                a = designs[k, 0]
                mode = modes[k]
                inv2a = 0.5 / a
                # Early exit per point (z-free, once per a): every leg's crank triangle
                # closes (ERRATA E3) exactly when (K - a)^2 <= rho^2 <= (K + a)^2, i.e. when
                # p_w^2 lies in [(K - a)^2 - X^2, (K + a)^2 - X^2]; over the three legs, p_w^2
                # in [Lq, Hq]. Widened by a relative 1e-9 it only discards points the exact
                # test in leg_rows (rho^2 - h^2 >= 0) rejects too, so results do not change.
                for i in range(m):
                    lo0 = (Kl0[i] - a) ** 2 - X0[i] * X0[i]
                    lo1 = (Kl1[i] - a) ** 2 - X1[i] * X1[i]
                    lo2 = (Kl2[i] - a) ** 2 - X2[i] * X2[i]
                    hi0 = (Kl0[i] + a) ** 2 - X0[i] * X0[i]
                    hi1 = (Kl1[i] + a) ** 2 - X1[i] * X1[i]
                    hi2 = (Kl2[i] + a) ** 2 - X2[i] * X2[i]
                    kmax = max(Kl0[i], max(Kl1[i], Kl2[i]))
                    xmax = max(X0[i] * X0[i], max(X1[i] * X1[i], X2[i] * X2[i]))
                    tol = 1e-9 * ((kmax + a) ** 2 + xmax) * (1.0 + kmax * inv2a)
                    Lq[i] = max(lo0, max(lo1, lo2)) - tol
                    Hq[i] = min(hi0, min(hi1, hi2)) + tol
                for iz in range(nz):
                    zk = zs[k, iz]
                    # candidates: points that pass the early exit at this shift
                    mc = 0
                    for i in range(m):
                        pw = Zc[i] + zk  # Algorithm 1 line 9, on a copy (ERRATA E12)
                        mc += (pw * pw >= Lq[i]) & (pw * pw <= Hq[i])
                    if mc == 0:
                        continue
                    dense = mc >= GATHER_BELOW * m
                    if not dense:
                        # gather the candidates' leg data into contiguous buffers; w goes
                        # back to the block positions (the same sums as the dense loop)
                        mc = 0
                        for i in range(m):
                            pw = Zc[i] + zk
                            cidx[mc] = i
                            mc += (pw * pw >= Lq[i]) & (pw * pw <= Hq[i])
                        for t in range(mc):
                            j = cidx[t]
                            gZ[t] = Zc[j]
                            gX0[t], gX1[t], gX2[t] = X0[j], X1[j], X2[j]
                            gC0[t], gC1[t], gC2[t] = C0[j], C1[j], C2[j]
                            gS0[t], gS1[t], gS2[t] = S0[j], S1[j], S2[j]
                            gK0[t], gK1[t], gK2[t] = Kl0[j], Kl1[j], Kl2[j]
                            gQ0[t], gQ1[t], gQ2[t] = Q0[j], Q1[j], Q2[j]
                    # Separate loops for the two modes on purpose: a `wellposed` test inside
                    # one loop was measured 5x slower for the whole Table 2 grid (30 s
                    # against 6 s), numba/LLVM does not unswitch it.
                    if wellposed:
                        if dense:
                            cb, gb = _wellposed_loop(
                                m, X0, X1, X2, C0, C1, C2, S0, S1, S2, Kl0, Kl1, Kl2, Q0, Q1,
                                Q2, Zc, zk, a, inv2a, cp0, cp1, cp2, sp0, sp1, sp2, cm1,
                                sm1, ch1, cm2, sm2, ch2, mode, det_margin, bw, be, bwg, bdet)
                        else:
                            cb, gb = _wellposed_loop(
                                mc, gX0, gX1, gX2, gC0, gC1, gC2, gS0, gS1, gS2, gK0, gK1,
                                gK2, gQ0, gQ1, gQ2, gZ, zk, a, inv2a, cp0, cp1, cp2, sp0,
                                sp1, sp2, cm1, sm1, ch1, cm2, sm2, ch2, mode, det_margin, gw,
                                ge, gwg, bdet)
                            bw[:m] = 0.0
                            be[:m] = 0.0
                            bwg[:m] = 0.0
                            for t in range(mc):
                                bw[cidx[t]] = gw[t]
                                be[cidx[t]] = ge[t]
                                bwg[cidx[t]] = gwg[t]
                        gcnt[kk, iz] += gb
                        swg[kk, iz] += _sum4(bwg[:m])
                        mdet[kk, iz] = min(mdet[kk, iz], _min4(bdet[:m if dense else mc]))
                    else:
                        if dense:
                            cb = _faithful_loop(
                                m, X0, X1, X2, C0, C1, C2, S0, S1, S2, Kl0, Kl1, Kl2, Q0, Q1,
                                Q2, Zc, zk, a, inv2a, cp0, cp1, cp2, sp0, sp1, sp2, cm1,
                                sm1, ch1, cm2, sm2, ch2, bw, be)
                        else:
                            cb = _faithful_loop(
                                mc, gX0, gX1, gX2, gC0, gC1, gC2, gS0, gS1, gS2, gK0, gK1,
                                gK2, gQ0, gQ1, gQ2, gZ, zk, a, inv2a, cp0, cp1, cp2, sp0,
                                sp1, sp2, cm1, sm1, ch1, cm2, sm2, ch2, gw, ge)
                            bw[:m] = 0.0
                            be[:m] = 0.0
                            for t in range(mc):
                                bw[cidx[t]] = gw[t]
                                be[cidx[t]] = ge[t]
                    cnt[kk, iz] += cb
                    sw[kk, iz] += _sum4(bw[:m])
                    se[kk, iz] += _sum4(be[:m])
        for kk in range(nk):
            for iz in range(nz):
                reached[k0 + kk, iz] = cnt[kk, iz]
                sum_w[k0 + kk, iz] = sw[kk, iz]
                sum_w_cond[k0 + kk, iz] = se[kk, iz]
                if wellposed:
                    good[k0 + kk, iz] = gcnt[kk, iz]
                    sum_w_good[k0 + kk, iz] = swg[kk, iz]
                    min_det[k0 + kk, iz] = mdet[kk, iz]


@njit(cache=True, inline="always", error_model="numpy")
def _smith(m00, m01, m02, m11, m12, m22):
    # The largest eigenvalue of a symmetric 3x3 matrix as base + scale * cos(acos(r) / 3)
    # (the closed form of _lam_max, whose special cases give scale 0 and r 1), branch-free
    # so that a loop over points vectorises; only the acos and cos are left to a scalar loop.
    p1 = m01 * m01 + m02 * m02 + m12 * m12
    q = (m00 + m11 + m22) / 3.0
    d0, d1, d2 = m00 - q, m11 - q, m22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1) / 6.0)
    ip = 1.0 / p
    b00, b11, b22 = d0 * ip, d1 * ip, d2 * ip
    b01, b02, b12 = m01 * ip, m02 * ip, m12 * ip
    det = (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02)
           + b02 * (b01 * b12 - b11 * b02))
    diag = p1 == 0.0
    flat = p == 0.0
    base = max(m00, max(m11, m22)) if diag else q
    scale = 0.0 if (diag | flat) else 2.0 * p
    r = 1.0 if (diag | flat) else 0.5 * det
    return base, scale, r


@njit(cache=True, inline="always", error_model="numpy")
def _cos_third(r):
    # cos(acos(r) / 3) with r clamped to [-1, 1], as in _lam_max
    if r <= -1.0:
        phi = math.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = math.acos(r) / 3.0
    return math.cos(phi)


@njit(cache=True, inline="always", error_model="numpy")
def _design(designs, k):
    # Design k's lengths [a, b, d, r, pv0] as the leg functions take them.
    a = designs[k, 0]
    b = designs[k, 1]
    return a, 0.5 / a, b, 2.0 * designs[k, 2], designs[k, 3], designs[k, 4], 1.0 / b


@njit(cache=True, parallel=True, error_model="numpy")
def _cond_kernel(X, Y, Z, designs, zs, consts, modes, det_margin, sel_k, sel_z, out_good,
                 out_sum):
    # Sum of 1/cond(J) over the good points of selected (design, z) pairs, on the same
    # expressions as _kernel (so the same points are good) and the closed form of _lam_max
    # (same values). Per block of points: a branch-free, vectorised loop up to the
    # eigenvalue parameters, a scalar loop for the acos and cos, a vectorised loop for
    # 1/cond = 1 / sqrt(lam_max(J^T J) lam_max(J^-1 J^-T)).
    npts = X.shape[0]
    (c, s, cm1, sm1, ch1, cm2, sm2, ch2, c3min, c3max,
     cp0, cp1, cp2, sp0, sp1, sp2) = _unpack(consts)
    for m in prange(sel_k.shape[0]):
        k = sel_k[m]
        a, inv2a, b, d2, r, pv0, invb = _design(designs, k)
        mode = modes[k]
        zk = zs[k, sel_z[m]]
        gcnt = 0
        buf = np.zeros(npts)
        gdb = np.empty(BLOCK, dtype=np.bool_)
        bj, sj, rj = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        bi, si, ri = np.empty(BLOCK), np.empty(BLOCK), np.empty(BLOCK)
        cj, ci = np.empty(BLOCK), np.empty(BLOCK)
        for j0 in range(0, npts, BLOCK):
            nb = min(BLOCK, npts - j0)
            for t in range(nb):
                j = j0 + t
                (ok, det, A00, A01, A02, A10, A11, A12, A20, A21, A22, B0, B1, B2,
                 L0, L1, L2) = three_legs(X[j], Y[j], Z[j] + zk, a, inv2a, b, d2, r, pv0,
                                          invb, c, s, c3min, c3max, cm1, sm1, ch1, cm2, sm2,
                                          ch2, cp0, cp1, cp2, sp0, sp1, sp2)
                gdb[t] = ok & (det * mode > 0.0) & (abs(det) >= det_margin * (L0 * L1 * L2))
                C00 = A11 * A22 - A12 * A21
                C01 = A12 * A20 - A10 * A22
                C02 = A10 * A21 - A11 * A20
                C10 = A02 * A21 - A01 * A22
                C11 = A00 * A22 - A02 * A20
                C12 = A01 * A20 - A00 * A21
                C20 = A01 * A12 - A02 * A11
                C21 = A02 * A10 - A00 * A12
                C22 = A00 * A11 - A01 * A10
                idet = 1.0 / det
                # J = adj(A_r) diag(B) / det A_r (eq 21); adj(A)[row, i] = C[i, row]
                J00, J10, J20 = C00 * B0 * idet, C01 * B0 * idet, C02 * B0 * idet
                J01, J11, J21 = C10 * B1 * idet, C11 * B1 * idet, C12 * B1 * idet
                J02, J12, J22 = C20 * B2 * idet, C21 * B2 * idet, C22 * B2 * idet
                # J^T J: its largest eigenvalue is sigma_max(J)^2
                bj[t], sj[t], rj[t] = _smith(
                    J00 * J00 + J10 * J10 + J20 * J20, J00 * J01 + J10 * J11 + J20 * J21,
                    J00 * J02 + J10 * J12 + J20 * J22, J01 * J01 + J11 * J11 + J21 * J21,
                    J01 * J02 + J11 * J12 + J21 * J22, J02 * J02 + J12 * J12 + J22 * J22)
                # J^-1 J^-T with J^-1 = B^-1 A_r (eq 29): largest eigenvalue 1/sigma_min(J)^2
                i0, i1, i2 = 1.0 / B0, 1.0 / B1, 1.0 / B2
                bi[t], si[t], ri[t] = _smith(
                    (A00 * A00 + A01 * A01 + A02 * A02) * i0 * i0,
                    (A00 * A10 + A01 * A11 + A02 * A12) * i0 * i1,
                    (A00 * A20 + A01 * A21 + A02 * A22) * i0 * i2,
                    (A10 * A10 + A11 * A11 + A12 * A12) * i1 * i1,
                    (A10 * A20 + A11 * A21 + A12 * A22) * i1 * i2,
                    (A20 * A20 + A21 * A21 + A22 * A22) * i2 * i2)
            for t in range(nb):
                if gdb[t]:
                    cj[t] = _cos_third(rj[t])
                    ci[t] = _cos_third(ri[t])
            for t in range(nb):
                lj = bj[t] + sj[t] * cj[t]
                li = bi[t] + si[t] * ci[t]
                g = gdb[t]
                gcnt += g
                buf[j0 + t] = 1.0 / math.sqrt(lj * li) if g else 0.0
        out_good[m] = gcnt
        out_sum[m] = _sum4(buf)


@njit(cache=True, parallel=True, error_model="numpy")
def _points_kernel(X, Y, Z, designs, zs, consts, sel_k, sel_z, out_ok, out_w, out_e):
    # Per point of selected (design, z) pairs: reached, eq 44 and w / |det A_r|, on the same
    # expressions as _faithful_loop (the same points are reached, w is the same number).
    npts = X.shape[0]
    (c, s, cm1, sm1, ch1, cm2, sm2, ch2, c3min, c3max,
     cp0, cp1, cp2, sp0, sp1, sp2) = _unpack(consts)
    for m in prange(sel_k.shape[0]):
        k = sel_k[m]
        a, inv2a, b, d2, r, pv0, invb = _design(designs, k)
        zk = zs[k, sel_z[m]]
        for j in range(npts):
            # Algorithm 1 lines 9-11, the shift on a copy (ERRATA E12)
            (ok, det, _, _, _, _, _, _, _, _, _, B0, B1, B2, L0, L1, L2) = three_legs(
                X[j], Y[j], Z[j] + zk, a, inv2a, b, d2, r, pv0, invb, c, s, c3min, c3max,
                cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0, sp1, sp2)
            w = abs(B0 * B1 * B2 / det)  # eq 44 = |det J|, J = A_r^-1 B
            out_ok[m, j] = ok
            out_w[m, j] = w if ok else 0.0
            out_e[m, j] = w * (L0 * L1 * L2) / abs(det) if ok else 0.0  # w / |det A_r|


#: the relative rounding error of a set's sum of eq 44 that :func:`evaluate_designs` leaves,
#: estimated as ``eps * sum(w / |det A_r|) / sum(w)``: above it, the set's points of largest
#: ``w / |det A_r|`` are recomputed in extended precision (:mod:`extended`) until the points
#: left in float64 are within it
REFINE_TOL = 1e-11

#: (design, z) pairs whose points one call of _points_kernel holds
_REFINE_BATCH = 64


def _refine_near_singular(X, Y, Z, designs, zs, consts, phi, out, tol=REFINE_TOL):
    # Recompute, in out.sum_w and out.sum_w_cond, the sets whose estimated rounding error
    # exceeds tol (see REFINE_TOL). Returns the number of points recomputed.
    eps = np.finfo(float).eps
    with np.errstate(invalid="ignore"):  # a w of inf (det A_r rounded to 0) is flagged too
        flag = (out.reached > 0) & ~(np.isfinite(out.sum_w_cond)
                                     & (eps * out.sum_w_cond <= tol * out.sum_w))
    sel_k, sel_z = (v.astype(np.int64) for v in np.nonzero(flag))
    npts = X.shape[0]
    c, s = consts[0], consts[1]
    done = 0
    for b0 in range(0, sel_k.size, _REFINE_BATCH):
        bk, bz = sel_k[b0:b0 + _REFINE_BATCH], sel_z[b0:b0 + _REFINE_BATCH]
        ok = np.zeros((bk.size, npts), np.bool_)
        w, e = np.zeros((bk.size, npts)), np.zeros((bk.size, npts))
        _points_kernel(X, Y, Z, designs, zs, consts, bk, bz, ok, w, e)
        for m, (k, iz) in enumerate(zip(bk, bz, strict=True)):
            idx = np.flatnonzero(ok[m])
            if idx.size != out.reached[k, iz]:
                raise RuntimeError("kernel passes disagree on the reached points (a kernel bug)")
            wm, em = w[m, idx], e[m, idx]
            finite = np.isfinite(em)
            key = np.where(finite, em, np.inf)  # det A_r rounded to 0: recompute first
            budget = tol * wm[finite].sum() / eps  # the sum of key the float64 points may keep
            # Points under budget / (2 n) keep at most half of it together; the others are
            # taken in decreasing key until what is left fits the budget.
            small = key <= 0.5 * budget / idx.size
            cand = np.flatnonzero(~small)
            order = cand[np.argsort(-key[cand], kind="stable")]
            tail = np.cumsum(key[order][::-1])[::-1] + key[small].sum()  # sum over order[i:]
            sel = order[:int(np.searchsorted(-tail, -budget))]  # up to the first tail <= budget
            j = idx[sel]
            wm[sel] = extended.eq44(designs[k], zs[k, iz], np.stack([X[j], Y[j], Z[j]], 1),
                                    c, s, phi)
            em[sel] = 0.0
            out.sum_w[k, iz] = wm.sum()
            out.sum_w_cond[k, iz] = em.sum()
            done += sel.size
    return done


@njit(cache=True, parallel=True, error_model="numpy")
def _mode_kernel(designs, consts, nsamp, out):
    # Sign of det A_r at the within-limits axis point of largest |det A_r| (0: none).
    (c, s, cm1, sm1, ch1, cm2, sm2, ch2, c3min, c3max,
     cp0, cp1, cp2, sp0, sp1, sp2) = _unpack(consts)
    for k in prange(designs.shape[0]):
        a, inv2a, b, d2, r, pv0, invb = _design(designs, k)
        zmax = 2.0 * (a + b + d2)
        best = -1.0
        sign = 0.0
        o0, X0, c30, s30, Kl0, q0 = leg_z_free(0.0, 0.0, b, d2, r, pv0, c, s, invb, c3min,
                                               c3max, cp0, sp0)
        o1, X1, c31, s31, Kl1, q1 = leg_z_free(0.0, 0.0, b, d2, r, pv0, c, s, invb, c3min,
                                               c3max, cp1, sp1)
        o2, X2, c32, s32, Kl2, q2 = leg_z_free(0.0, 0.0, b, d2, r, pv0, c, s, invb, c3min,
                                               c3max, cp2, sp2)
        if not (o0 & o1 & o2):
            out[k] = 0.0
            continue
        for iz in range(nsamp):
            pw = 1e-4 + (zmax - 1e-4) * iz / (nsamp - 1)
            (ok, det, _, _, _, _, _, _, _, _, _, _, _, _, L0, L1, L2) = three_rows(
                X0, X1, X2, c30, c31, c32, s30, s31, s32, Kl0, Kl1, Kl2, q0, q1, q2, pw, a,
                inv2a, cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0, sp1, sp2)
            if not ok:
                continue
            adet = abs(det) / (L0 * L1 * L2)  # rows were scaled by lam_i (see leg_rows)
            if adet > best:
                best = adet
                sign = 1.0 if det > 0 else (-1.0 if det < 0 else 0.0)
        out[k] = sign


def _check_cloud(cloud_xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    xyz = np.asarray(cloud_xyz, dtype=float)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(xyz) == 0:
        raise ValueError(f"cloud_xyz must have shape (N, 3) with N >= 1, got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        row = int(np.flatnonzero(~np.all(np.isfinite(xyz), axis=1))[0])
        raise ValueError(f"cloud_xyz row {row} is not finite: {xyz[row].tolist()}")
    # Fresh writable C arrays: numba compiles (and caches) one specialisation only.
    return (np.array(xyz[:, 0], order="C"), np.array(xyz[:, 1], order="C"),
            np.array(xyz[:, 2], order="C"))


def _check_designs(designs) -> np.ndarray:
    designs = np.array(designs, dtype=float, order="C")
    if designs.ndim != 2 or designs.shape[1] != 5:
        raise ValueError(f"designs must have shape (n, 5) [a, b, d, r, pv0], got {designs.shape}")
    if not np.all(np.isfinite(designs)):
        raise ValueError("designs must be finite")
    for col, name in enumerate(("a", "b", "d", "r")):
        if np.any(designs[:, col] <= 0):
            bad = designs[designs[:, col] <= 0][0]
            raise ValueError(f"design {name} must be positive, got {bad.tolist()} (m)")
    return designs


def _empty_output(n: int, nz: int) -> GridOutput:
    return GridOutput(np.zeros((n, nz), np.int64), np.zeros((n, nz)),
                      np.zeros((n, nz), np.int64), np.zeros((n, nz)), np.zeros((n, nz)),
                      np.full((n, nz), np.inf), np.zeros((n, nz)))


def mode_signs(params: FalconParams, designs, *, joint_limits: bool = True) -> np.ndarray:
    """Working assembly mode (sign of ``det A_r``) of each design ``(n, 5)``; 0 where the
    axis has no point within the joint limits (with ``joint_limits=False``: no reachable
    point)."""
    designs = _check_designs(designs)
    out = np.zeros(len(designs))
    _mode_kernel(designs, kernel_constants(params, joint_limits=joint_limits).consts,
                 MODE_AXIS_SAMPLES, out)
    return out


def evaluate_designs(
    params: FalconParams,
    cloud_xyz,
    designs,
    zs,
    *,
    wellposed: bool = False,
    det_margin: float = 0.05,
    modes=None,
    cond_min_good: int = 0,
    joint_limits: bool = True,
) -> GridOutput:
    """Evaluate Algorithm 1's inner loop (lines 8-16) for many designs at once.

    Parameters
    ----------
    params : the fixed part (c, s, phi, joint limits) comes from here.
    cloud_xyz : ``(N, 3)`` points in the base frame, metres; never modified (ERRATA E12).
    designs : ``(n, 5)`` rows ``[a, b, d, r, pv0]`` in metres.
    zs : ``(n_z,)`` shifts for every design, or ``(n, n_z)`` per design, metres.
    wellposed : also compute the well-posed quantities (see :class:`GridOutput`).
    det_margin : singularity margin on ``|det A_r|`` (dimensionless).
    modes : ``(n,)`` working-mode signs; default :func:`mode_signs`.
    cond_min_good : compute ``sum_inv_cond`` (the costly part) only where at least this many
        points are good; elsewhere it is NaN. Use it to skip designs that fail a coverage
        constraint anyway.
    joint_limits : a point counts only inside the joint ranges of ``params`` (default, the
        designer's rule); False: wherever the inverse model exists for every leg (Algorithm 1
        as the thesis states it, the faithful mode). Also the rule of the default ``modes``.
    """
    X, Y, Z = _check_cloud(cloud_xyz)
    designs = _check_designs(designs)
    n = len(designs)
    zs = np.asarray(zs, dtype=float)
    if zs.ndim == 1:
        zs = np.broadcast_to(zs, (n, zs.size))
    zs = np.array(zs, order="C")
    if zs.shape[0] != n or zs.shape[1] == 0 or not np.all(np.isfinite(zs)):
        raise ValueError(f"zs must be (n_z,) or ({n}, n_z) finite shifts, got {zs.shape}")
    if not det_margin >= 0:
        raise ValueError(f"det_margin must be >= 0, got {det_margin!r}")
    consts = kernel_constants(params, joint_limits=joint_limits).consts
    if wellposed:
        modes = (mode_signs(params, designs, joint_limits=joint_limits) if modes is None
                 else np.asarray(modes, float))
    else:
        modes = np.zeros(n)
    nz = zs.shape[1]
    out = _empty_output(n, nz)
    modes = np.array(modes, dtype=float, order="C")
    # Group designs that differ only in a (their leg data is shared); results go back in the
    # caller's order. The grouping does not change any design's arithmetic.
    order = np.lexsort((designs[:, 0], designs[:, 4], designs[:, 3], designs[:, 2],
                        designs[:, 1]))
    ds = np.ascontiguousarray(designs[order])
    same = np.all(ds[1:, 1:5] == ds[:-1, 1:5], axis=1)
    starts = np.concatenate([[0], np.flatnonzero(~same) + 1, [n]]).astype(np.int64)
    part = _empty_output(n, nz)
    # Groups differ in cost (the early exits): threads take them one at a time (dynamic
    # scheduling) instead of in two fixed halves; each group's sums are the same either way.
    with numba.parallel_chunksize(1):
        _kernel(X, Y, Z, ds, starts, np.ascontiguousarray(zs[order]), consts,
                np.ascontiguousarray(modes[order]), float(det_margin), bool(wellposed),
                part.reached, part.sum_w, part.good, part.sum_w_good, part.min_abs_det,
                part.sum_w_cond)
    for f in range(len(GridOutput._fields)):
        out[f][order] = part[f]
    _refine_near_singular(X, Y, Z, designs, zs, consts, np.asarray(params.phi, float), out)
    if wellposed:
        sel_k, sel_z = np.nonzero(out.good >= max(int(cond_min_good), 1))
        out.sum_inv_cond[:] = np.nan
        out.sum_inv_cond[out.good == 0] = 0.0
        if sel_k.size:
            g = np.zeros(sel_k.size, np.int64)
            sums = np.zeros(sel_k.size)
            _cond_kernel(X, Y, Z, designs, zs, consts, modes, float(det_margin),
                         sel_k.astype(np.int64), sel_z.astype(np.int64), g, sums)
            if not np.array_equal(g, out.good[sel_k, sel_z]):
                raise RuntimeError("kernel passes disagree on the good points (a kernel bug)")
            out.sum_inv_cond[sel_k, sel_z] = sums
    return out


def set_threads(n: int | None) -> int:
    """Set the number of kernel threads (default: all cores); returns the number in use."""
    if n is not None:
        if not 1 <= int(n) <= numba.config.NUMBA_NUM_THREADS:
            raise ValueError(
                f"threads must be in 1..{numba.config.NUMBA_NUM_THREADS}, got {n!r}"
            )
        numba.set_num_threads(int(n))
    return numba.get_num_threads()

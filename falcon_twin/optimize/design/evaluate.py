"""Batched numba kernels of the designer's objectives, per design over a pose cloud.

Each design is one row of a packed array (:func:`pack`): lengths, the mounting offset ``z``,
``c``, ``s``, its own joint ranges (as the arc tests of :mod:`falcon_twin.optimize.kernel`),
``phi``, and the two gravity loads of eq 42. The leg geometry is the trig-free, division-free
IGM of :mod:`falcon_twin.optimize.legs` (``leg_z_free``, ``leg_rows``: eqs 8-13 with the ERRATA,
``A_r`` rows and ``B_i`` scaled by ``lam_i > 0``); from it, per cloud point ``p + z e_z``:

* ``J = A_r^-1 B`` (eq 21) as ``adj(A_r) diag(B) / det A_r`` (scale-free in ``lam_i``);
* gravity torques ``G_i = a (m_a/2 + m_b) g cos th1_i + m_p g (J^T e_z)_i`` (eq 42, ``g`` along
  ``-gravity``), with ``cos th1_i`` recovered from the scaled ``A_r`` row:
  ``a cos th1 = X - K cos th2`` (eq 5), ``lam cos th2 s3 = A_i1 cos phi + A_i2 sin phi``;
* the force rendered in every direction: with joint torques ``|tau_i| <= tau_max`` and
  ``tau = J^T F + G`` (the statics of eq 39, ``tau = J^T F`` by ERRATA E5) the renderable
  forces are the slabs ``|j_i . F + G_i| <= tau_max`` (``j_i`` column ``i`` of ``J``); the
  largest ball about ``F = 0`` inside all of them has radius
  ``f = min_i (tau_max - |G_i|) / |j_i|`` (negative: gravity alone exceeds a motor);
* the joint torque that ``f_target`` in every direction would need:
  ``max_i (f_target |j_i| + |G_i|)``;
* resolution: the platform step of one encoder count on one joint, ``|j_i| / counts_per_rad``,
  worst over the legs;
* dexterity ``1/cond(J) = sqrt(lam_min / lam_max)`` of ``J^T J``: ``lam_max`` by the closed
  form of :mod:`falcon_twin.optimize.kernel`, the others from the trace and
  ``det(J^T J) = det(J)^2``;
* ``det A_r = det(scaled) / (lam_1 lam_2 lam_3)`` (eqs 22-26).

A point is *covered* (good) when every leg closes within the design's joint ranges, ``det A_r``
has the sign of the working mode (the rule of :func:`falcon_twin.workspace.home_position`: the
sign at the within-range axis point of largest ``|det A_r|``) and ``|det A_r| >= det_margin``.

The *hazard* check samples the covered region (the cloud's box widened by a margin, plus the
cloud): any sample within the joint ranges whose ``det A_r`` has the other sign is a
configuration of the other assembly mode the stops do not exclude; the smallest
``mode * det A_r`` over the within-range samples is returned (negative: hazard).

No fast-math; reachability is decided on the arccos arguments (ERRATA E3), as in the kernel.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from falcon_twin.optimize.kernel import MODE_AXIS_SAMPLES, _arc, _lam_max
from falcon_twin.optimize.legs import leg_z_free, three_rows

__all__ = ["NPACK", "METRICS", "pack", "evaluate_packed", "point_maps", "PointMaps",
           "mode_signs"]

#: columns of a packed design row
_COLS = ("a", "b", "d", "r", "pv0", "z", "c", "s", "cm1", "sm1", "ch1", "cm2", "sm2", "ch2",
         "c3min", "c3max", "cp0", "cp1", "cp2", "sp0", "sp1", "sp2", "crank", "m_p")
NPACK = len(_COLS)

#: columns of the per-design output of :func:`evaluate_packed`
METRICS = ("good", "within", "force_min", "force_median", "torque_needed", "step_max",
           "inv_cond_mean", "inv_cond_min", "det_min", "hazard_det_min", "hazard_count",
           "mode")


def pack(cols: dict[str, np.ndarray], ranges: dict[str, np.ndarray], masses: dict,
         phi_base) -> np.ndarray:
    """Pack designs into ``(n, NPACK)`` rows. ``cols``: ``a, b, d, r, pv0, z, c, s, phi``
    (offset added to ``phi_base``), ``(n,)`` SI; ``ranges``: ``theta1, theta2_rel, theta3``
    ``(n, 2)`` rad; ``masses``: ``m_a, m_b, m_c, payload`` ``(n,)`` kg."""
    n = len(cols["a"])
    P = np.zeros((n, NPACK))
    for i, k in enumerate(("a", "b", "d", "r", "pv0", "z", "c", "s")):
        P[:, i] = cols[k]
    for k in range(n):
        P[k, 8:11] = _arc(tuple(ranges["theta1"][k]), "theta1_range")[:3]
        P[k, 11:14] = _arc(tuple(ranges["theta2_rel"][k]), "theta2_rel_range")[:3]
    P[:, 14] = np.cos(ranges["theta3"][:, 1])
    P[:, 15] = np.cos(ranges["theta3"][:, 0])
    phi = np.asarray(phi_base, dtype=float)[None, :] + np.asarray(cols["phi"])[:, None]
    P[:, 16:19] = np.cos(phi)
    P[:, 19:22] = np.sin(phi)
    P[:, 22] = cols["a"] * (0.5 * masses["m_a"] + masses["m_b"])  # eq 42, first term
    P[:, 23] = 3.0 * masses["m_b"] + masses["m_c"] + masses["payload"]  # eq 37 (+ probe)
    return P


@njit(cache=True, inline="always", error_model="numpy")
def _row(P, k):
    return (P[k, 0], P[k, 1], 2.0 * P[k, 2], P[k, 3], P[k, 4], P[k, 5], P[k, 6], P[k, 7],
            P[k, 8], P[k, 9], P[k, 10], P[k, 11], P[k, 12], P[k, 13], P[k, 14], P[k, 15],
            P[k, 16], P[k, 17], P[k, 18], P[k, 19], P[k, 20], P[k, 21])


@njit(cache=True, inline="always", error_model="numpy")
def _config(P, k, x, y, pw):
    # IGM of the three legs at (x, y, pw) (eqs 8-13, ERRATA E1-E3 via the kernel's legs).
    # Returns ok (all legs close within the ranges), det A_r (unscaled), and the scaled rows.
    (a, b, d2, r, pv0, _z, c, s, cm1, sm1, ch1, cm2, sm2, ch2, c3min, c3max,
     cp0, cp1, cp2, sp0, sp1, sp2) = _row(P, k)
    invb = 1.0 / b
    inv2a = 0.5 / a
    o0, X0, c30, s30, K0, q0 = leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp0, sp0)
    o1, X1, c31, s31, K1, q1 = leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp1, sp1)
    o2, X2, c32, s32, K2, q2 = leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp2, sp2)
    if not (o0 & o1 & o2):  # a th3 outside its range (eq 9): no need for the rest
        z0 = 0.0
        return (False, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0,
                z0, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0, z0)
    (ok, dets, A00, A01, A02, A10, A11, A12, A20, A21, A22, B0, B1, B2, L0, L1, L2) = \
        three_rows(X0, X1, X2, c30, c31, c32, s30, s31, s32, K0, K1, K2, q0, q1, q2, pw, a,
                   inv2a, cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0, sp1, sp2)
    # dets: det A_r (eqs 22-26) with the rows times lam_i
    lam = L0 * L1 * L2
    det = dets / lam if ok else 0.0
    return (ok, det, dets, A00, A01, A02, A10, A11, A12, A20, A21, A22, B0, B1, B2,
            X0, X1, X2, K0, K1, K2, s30, s31, s32, L0, L1, L2)


@njit(cache=True, error_model="numpy")
def _mode(P, k, nsamp):
    # Working assembly mode: sign of det A_r at the within-range axis point of largest
    # |det A_r| among nsamp points z in [1e-4, 2 (a + b + 2d)] (workspace.home_position).
    zmax = 2.0 * (P[k, 0] + P[k, 1] + 2.0 * P[k, 2])
    best = -1.0
    sign = 0.0
    for iz in range(nsamp):
        pw = 1e-4 + (zmax - 1e-4) * iz / (nsamp - 1)
        cfg = _config(P, k, 0.0, 0.0, pw)
        if cfg[0] and abs(cfg[1]) > best:
            best = abs(cfg[1])
            sign = 1.0 if cfg[1] > 0 else (-1.0 if cfg[1] < 0 else 0.0)
    return sign


@njit(cache=True, inline="always", error_model="numpy")
def _point(P, k, x, y, pw, mode, det_margin, gx, gy, gz, tau_max, f_target):
    # Everything at one point. Returns (within, good, det, f, torque, step, inv_cond).
    cfg = _config(P, k, x, y, pw)
    (ok, det, dets, A00, A01, A02, A10, A11, A12, A20, A21, A22, B0, B1, B2,
     X0, X1, X2, K0, K1, K2, s30, s31, s32, L0, L1, L2) = cfg
    if not ok:
        return False, False, 0.0, 0.0, 0.0, 0.0, 0.0
    good = (det * mode > 0.0) & (abs(det) >= det_margin)
    if not good:
        return True, False, det, 0.0, 0.0, 0.0, 0.0
    a = P[k, 0]
    crank = P[k, 22]
    m_p = P[k, 23]
    cp0, cp1, cp2, sp0, sp1, sp2 = P[k, 16], P[k, 17], P[k, 18], P[k, 19], P[k, 20], P[k, 21]
    C00 = A11 * A22 - A12 * A21
    C01 = A12 * A20 - A10 * A22
    C02 = A10 * A21 - A11 * A20
    C10 = A02 * A21 - A01 * A22
    C11 = A00 * A22 - A02 * A20
    C12 = A01 * A20 - A00 * A21
    C20 = A01 * A12 - A02 * A11
    C21 = A02 * A10 - A00 * A12
    C22 = A00 * A11 - A01 * A10
    idet = 1.0 / dets
    # J = adj(A_r) diag(B) / det A_r (eq 21); column i is the rate of p per th1_i
    J00, J10, J20 = C00 * B0 * idet, C01 * B0 * idet, C02 * B0 * idet
    J01, J11, J21 = C10 * B1 * idet, C11 * B1 * idet, C12 * B1 * idet
    J02, J12, J22 = C20 * B2 * idet, C21 * B2 * idet, C22 * B2 * idet
    n0 = math.sqrt(J00 * J00 + J10 * J10 + J20 * J20)
    n1 = math.sqrt(J01 * J01 + J11 * J11 + J21 * J21)
    n2 = math.sqrt(J02 * J02 + J12 * J12 + J22 * J22)
    # cos/sin th1 per leg: a cos th1 = X - K cos th2, a sin th1 = p_w - K sin th2 (eqs 5, 7),
    # with lam cos th2 s3 = A_i1 cos phi + A_i2 sin phi and lam sin th2 s3 = A_i3 (eqs 24-26)
    ca0 = (X0 - K0 * (A00 * cp0 + A01 * sp0) / (L0 * s30)) / a
    sa0 = (pw - K0 * A02 / (L0 * s30)) / a
    ca1 = (X1 - K1 * (A10 * cp1 + A11 * sp1) / (L1 * s31)) / a
    sa1 = (pw - K1 * A12 / (L1 * s31)) / a
    ca2 = (X2 - K2 * (A20 * cp2 + A21 * sp2) / (L2 * s32)) / a
    sa2 = (pw - K2 * A22 / (L2 * s32)) / a
    # G = -crank d(tip)/d(th1) . gravity - m_p J^T gravity (eq 42; tip derivative
    # (-sin th1 cos phi, -sin th1 sin phi, cos th1) per unit a)
    G0 = -crank * (-sa0 * (cp0 * gx + sp0 * gy) + ca0 * gz) - m_p * (J00 * gx + J10 * gy
                                                                      + J20 * gz)
    G1 = -crank * (-sa1 * (cp1 * gx + sp1 * gy) + ca1 * gz) - m_p * (J01 * gx + J11 * gy
                                                                      + J21 * gz)
    G2 = -crank * (-sa2 * (cp2 * gx + sp2 * gy) + ca2 * gz) - m_p * (J02 * gx + J12 * gy
                                                                      + J22 * gz)
    f = min((tau_max - abs(G0)) / n0, min((tau_max - abs(G1)) / n1, (tau_max - abs(G2)) / n2))
    torque = max(f_target * n0 + abs(G0), max(f_target * n1 + abs(G1), f_target * n2 + abs(G2)))
    step = max(n0, max(n1, n2))
    # 1/cond(J) = sqrt(lam_min / lam_max) of M = J^T J: lam_max by the kernel's closed form;
    # the other two are the roots of t^2 - S t + Pd with S = tr M - lam_max and
    # Pd = det M / lam_max, det M = det(J)^2 = (B_1 B_2 B_3 / det A_r)^2 (eq 21), the small
    # root taken as Pd / (large root) (no cancellation)
    m01 = J00 * J01 + J10 * J11 + J20 * J21
    m02 = J00 * J02 + J10 * J12 + J20 * J22
    m12 = J01 * J02 + J11 * J12 + J21 * J22
    lmax = _lam_max(n0 * n0, m01, m02, n1 * n1, m12, n2 * n2)
    detJ = B0 * B1 * B2 * idet
    S = n0 * n0 + n1 * n1 + n2 * n2 - lmax
    Pd = detJ * detJ / lmax
    disc = S * S - 4.0 * Pd
    lmid = 0.5 * (S + math.sqrt(disc if disc > 0.0 else 0.0))
    lmin = Pd / lmid
    return True, True, det, f, torque, step, math.sqrt(lmin / lmax)


@njit(cache=True, parallel=True, error_model="numpy")
def _evaluate(X, Y, Z, HX, HY, HZ, P, det_margin, gvec, tau_max, f_target, nsamp, out):
    npts = X.shape[0]
    nh = HX.shape[0]
    gx, gy, gz = gvec[0], gvec[1], gvec[2]
    for k in prange(P.shape[0]):
        mode = _mode(P, k, nsamp)
        zk = P[k, 5]
        fbuf = np.empty(npts)
        ngood = 0
        nwithin = 0
        fmin = np.inf
        tmax = 0.0
        smax = 0.0
        icsum = 0.0
        icmin = np.inf
        dmin = np.inf
        hmin = np.inf
        hcount = 0
        for j in range(npts):
            w, g, det, f, tq, st, ic = _point(P, k, X[j], Y[j], Z[j] + zk, mode, det_margin,
                                              gx, gy, gz, tau_max, f_target)
            if w:
                nwithin += 1
                sd = det * mode
                hmin = min(hmin, sd)
                hcount += sd <= 0.0
            if g:
                fbuf[ngood] = f
                ngood += 1
                fmin = min(fmin, f)
                tmax = max(tmax, tq)
                smax = max(smax, st)
                icsum += ic
                icmin = min(icmin, ic)
                dmin = min(dmin, abs(det))
        for j in range(nh):
            cfg = _config(P, k, HX[j], HY[j], HZ[j] + zk)
            if cfg[0]:
                sd = cfg[1] * mode
                hmin = min(hmin, sd)
                hcount += sd <= 0.0
        out[k, 0] = ngood
        out[k, 1] = nwithin
        out[k, 11] = mode
        out[k, 9] = hmin
        out[k, 10] = hcount
        if ngood > 0:
            out[k, 2] = fmin
            out[k, 3] = np.median(fbuf[:ngood])
            out[k, 4] = tmax
            out[k, 5] = smax
            out[k, 6] = icsum / ngood
            out[k, 7] = icmin
            out[k, 8] = dmin
        else:
            for c in range(2, 9):
                out[k, c] = np.nan


def mode_signs(P: np.ndarray) -> np.ndarray:
    """Working-mode sign of each packed design (0: no within-range axis point)."""
    return np.array([_mode(P, k, MODE_AXIS_SAMPLES) for k in range(len(P))])


def evaluate_packed(cloud_xyz, hazard_xyz, P, *, det_margin: float, gravity, tau_max: float,
                    f_target: float) -> np.ndarray:
    """Objectives of packed designs ``P`` ``(n, NPACK)`` on ``cloud_xyz`` ``(N, 3)`` (base
    frame, metres; each design's ``z`` is added on the fly), with the hazard samples
    ``hazard_xyz`` ``(H, 3)`` in the same frame. Returns ``(n, len(METRICS))``: see
    :data:`METRICS` (forces N, torque N m, step m/rad, NaN where nothing is covered)."""
    X, Y, Z = (np.ascontiguousarray(np.asarray(cloud_xyz, float)[:, i]) for i in range(3))
    H = np.asarray(hazard_xyz, float).reshape(-1, 3)
    HX, HY, HZ = (np.ascontiguousarray(H[:, i]) for i in range(3))
    P = np.ascontiguousarray(P, dtype=float)
    out = np.zeros((len(P), len(METRICS)))
    _evaluate(X, Y, Z, HX, HY, HZ, P, float(det_margin),
              np.ascontiguousarray(np.asarray(gravity, float)), float(tau_max),
              float(f_target), MODE_AXIS_SAMPLES, out)
    return out


class PointMaps(NamedTuple):
    """Per cloud point of one design, ``(N,)``: ``within`` (joint ranges), ``good``
    (covered), ``det`` (``det A_r``), and over good points (NaN elsewhere) ``force`` (N),
    ``torque`` (N m for ``f_target``), ``step`` (m/rad), ``inv_cond``."""

    within: np.ndarray
    good: np.ndarray
    det: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    step: np.ndarray
    inv_cond: np.ndarray
    mode: float


@njit(cache=True, error_model="numpy")
def _maps(X, Y, Z, P, mode, det_margin, gvec, tau_max, f_target, out_b, out_f):
    for j in range(X.shape[0]):
        w, g, det, f, tq, st, ic = _point(P, 0, X[j], Y[j], Z[j] + P[0, 5], mode, det_margin,
                                          gvec[0], gvec[1], gvec[2], tau_max, f_target)
        out_b[j, 0] = w
        out_b[j, 1] = g
        out_f[j, 0] = det
        out_f[j, 1] = f
        out_f[j, 2] = tq
        out_f[j, 3] = st
        out_f[j, 4] = ic


def point_maps(cloud_xyz, P_row, *, det_margin: float, gravity, tau_max: float,
               f_target: float) -> PointMaps:
    """Per-point quantities of one packed design ``(NPACK,)`` over ``cloud_xyz`` (N, 3)."""
    P = np.ascontiguousarray(np.asarray(P_row, float).reshape(1, NPACK))
    X, Y, Z = (np.ascontiguousarray(np.asarray(cloud_xyz, float)[:, i]) for i in range(3))
    mode = float(_mode(P, 0, MODE_AXIS_SAMPLES))
    ob = np.zeros((len(X), 2), dtype=np.bool_)
    of = np.zeros((len(X), 5))
    _maps(X, Y, Z, P, mode, float(det_margin), np.asarray(gravity, float), float(tau_max),
          float(f_target), ob, of)
    good = ob[:, 1]
    nan = np.where(good, 1.0, np.nan)
    det = np.where(ob[:, 0], of[:, 0], np.nan)
    return PointMaps(ob[:, 0], good, det, of[:, 1] * nan, of[:, 2] * nan, of[:, 3] * nan,
                     of[:, 4] * nan, mode)

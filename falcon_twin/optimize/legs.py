"""One leg of the Falcon at one cloud point, as the optimisation kernels compute it.

The trig-free, division-free inverse geometric model (eqs 8-13 with ERRATA E1-E3, in the
closed form of E3) and the leg's row of ``A_r`` and ``B_i`` (eqs 24-27), each multiplied by
``lam_i = K rho^4 > 0``; the derivation is in :mod:`falcon_twin.optimize.kernel`.

:func:`leg_z_free` is the part that does not depend on the shift ``z`` (eqs 8-9),
:func:`leg_rows` the rest, :func:`three_rows` the rest of the three legs and ``det A_r``,
:func:`three_legs` all of it at one point. They
are numba functions inlined into the kernels (:mod:`falcon_twin.optimize.kernel`,
:mod:`falcon_twin.optimize.design.evaluate`); their Python source, which uses nothing but
arithmetic, comparisons, ``math.sqrt`` and each other, also runs on mpmath numbers
(:mod:`falcon_twin.optimize.extended`), so the extended-precision path computes the very same
formulas.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["leg_rows", "leg_z_free", "three_legs", "three_rows"]


@njit(cache=True, inline="always", error_model="numpy")
def leg_rows(Xl, pw, base, K, c3, s3, cp, sp, a, inv2a, cm1, sm1, ch1, cm2, sm2, ch2):
    # One leg's IGM (ERRATA E3 closed form, trig-free, division-free), its joint limits, and
    # its row of A_r and B_i both multiplied by lam = K rho^4 > 0.
    # With rho^2 = X^2 + p_w^2 and h = rho g = (rho^2 + a^2 - K^2) / (2a) (g the arccos
    # argument of ERRATA E3): |g| <= 1  <=>  rho^2 - h^2 >= 0 (and rho > 0), and
    # Cc = rho^2 cos th1 = X h + p_w sqrt(rho^2 - h^2), Ss = rho^2 sin th1 = p_w h - X sqrt(.);
    # U = rho^2 (X - a cos th1) = rho^2 K cos th2, W = rho^2 K sin th2 (eq 13, ERRATA E2);
    # P = K rho^4 cos(th2 - th1), Q = K rho^4 sin(th2 - th1).
    # Scaling row i of A_r and B_i by the same lam_i > 0 leaves J = A_r^-1 B, w (eq 44) and
    # the sign of det A_r unchanged; det A_r itself is det(scaled) / (lam_1 lam_2 lam_3).
    rho2 = Xl * Xl + pw * pw
    h = (rho2 + base) * inv2a
    disc = rho2 - h * h
    ok = (disc >= 0.0) & (rho2 > 0.0)
    sq = math.sqrt(disc if disc > 0.0 else 0.0)
    Cc = Xl * h + pw * sq
    Ss = pw * h - Xl * sq
    ok = ok & (Cc * cm1 + Ss * sm1 >= ch1 * rho2)  # theta1_range as an arc test
    U = Xl * rho2 - a * Cc
    W = pw * rho2 - a * Ss
    P = U * Cc + W * Ss
    Q = W * Cc - U * Ss
    lam = K * rho2 * rho2
    ok = ok & (P * cm2 + Q * sm2 >= ch2 * lam)  # theta2_rel_range as an arc test
    Ur = U * rho2  # lam cos th2
    A0 = Ur * s3 * cp - lam * c3 * sp  # eq 24, times lam
    A1 = Ur * s3 * sp + lam * c3 * cp  # eq 25, times lam
    A2 = W * rho2 * s3  # eq 26, times lam
    B = a * Q * s3  # eq 27, times lam
    return ok, A0, A1, A2, B, lam


@njit(cache=True, inline="always", error_model="numpy")
def leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max, cp, sp):
    # z-independent part of one leg at one point: eq 8 (u, v), eq 9 (th3), X = p_u + c, K
    # and K^2 (K = 2d + b sin th3).
    c3 = (-sp * x + cp * y + pv0 - s) * invb  # eq 9
    ok = (c3 >= c3min) & (c3 <= c3max)  # theta3_range (inside [0, pi], so |c3| <= 1)
    one = 1.0 - c3 * c3
    s3 = math.sqrt(one if one > 0.0 else 0.0)
    K = d2 + b * s3
    return ok, cp * x + sp * y - r + c, c3, s3, K, K * K


@njit(cache=True, inline="always", error_model="numpy")
def three_rows(X0, X1, X2, c30, c31, c32, s30, s31, s32, K0, K1, K2, q0, q1, q2, pw, a,
               inv2a, cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0, sp1, sp2):
    # The three legs at height pw from their z-free parts (leg_z_free's X, c3, s3, K, K^2):
    # ok (every crank triangle closes within the ranges), det A_r times lam_0 lam_1 lam_2
    # (eqs 22-26), the rows of A_r and B times lam_i (eqs 24-27), and lam_i. (At most 30
    # arguments: CPython passes more as a tuple, which numba cannot inline.)
    a2 = a * a
    ok0, A00, A01, A02, B0, L0 = leg_rows(X0, pw, a2 - q0, K0, c30, s30, cp0, sp0, a, inv2a,
                                          cm1, sm1, ch1, cm2, sm2, ch2)
    ok1, A10, A11, A12, B1, L1 = leg_rows(X1, pw, a2 - q1, K1, c31, s31, cp1, sp1, a, inv2a,
                                          cm1, sm1, ch1, cm2, sm2, ch2)
    ok2, A20, A21, A22, B2, L2 = leg_rows(X2, pw, a2 - q2, K2, c32, s32, cp2, sp2, a, inv2a,
                                          cm1, sm1, ch1, cm2, sm2, ch2)
    det = (A00 * (A11 * A22 - A12 * A21) + A01 * (A12 * A20 - A10 * A22)
           + A02 * (A10 * A21 - A11 * A20))
    return (ok0 & ok1 & ok2, det, A00, A01, A02, A10, A11, A12, A20, A21, A22, B0, B1, B2,
            L0, L1, L2)


@njit(cache=True, inline="always", error_model="numpy")
def three_legs(x, y, pw, a, inv2a, b, d2, r, pv0, invb, c, s, c3min, c3max,
               cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0, sp1, sp2):
    # The three legs at one point (x, y) and height pw (the cloud point shifted by z):
    # leg_z_free, then three_rows; ok also holds the th3 range tests (Algorithm 1 line 11).
    o0, X0, c30, s30, K0, q0 = leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max,
                                          cp0, sp0)
    o1, X1, c31, s31, K1, q1 = leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max,
                                          cp1, sp1)
    o2, X2, c32, s32, K2, q2 = leg_z_free(x, y, b, d2, r, pv0, c, s, invb, c3min, c3max,
                                          cp2, sp2)
    rows = three_rows(X0, X1, X2, c30, c31, c32, s30, s31, s32, K0, K1, K2, q0, q1, q2, pw, a,
                      inv2a, cm1, sm1, ch1, cm2, sm2, ch2, cp0, cp1, cp2, sp0, sp1, sp2)
    return (o0 & o1 & o2 & rows[0],) + rows[1:]

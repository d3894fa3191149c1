"""Geometric and kinematic models of the Falcon (thesis section 3.1-3.3, corrected by ERRATA).

Frames and units: positions are the platform point p in the robot base frame XYZ (metres),
z pointing away from the base (out of the device), gravity along -z in the thesis's mounting.
Leg i has the frame UVW of eq 8, rotated by ``phi_i`` about z. Angles are radians:
``theta1`` the actuated crank angles, ``theta2`` the absolute knee angles, ``theta3`` the
parallelogram angles, each of shape ``(..., 3)`` (one per leg).

Every function is vectorised over any leading batch shape and imports numpy only.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from falcon_twin.params import FalconParams

__all__ = [
    "IKResult",
    "FKResult",
    "UnreachableError",
    "NotConvergedError",
    "leg_frame_points",
    "inverse",
    "inverse_point",
    "forward",
    "forward_point",
    "constraint_matrices",
    "jacobian",
    "jacobian_dot",
    "passive_rates",
    "manipulability",
    "condition_number",
    "det_Ar",
    "default_guess",
    "wrap_angle",
    "wrap_angle_scalar",
]


class UnreachableError(ValueError):
    """A platform position has no inverse-geometric solution or violates a joint limit."""


class NotConvergedError(RuntimeError):
    """Forward geometry did not converge for some actuated angles."""


def wrap_angle(angle):
    """Angles wrapped to ``[-pi, pi)``, rad, any shape (the one angle wrap of the package; the
    joint limits, the knee angle ``theta2 - theta1`` and angle differences use it)."""
    return np.remainder(angle + np.pi, 2.0 * np.pi) - np.pi


def wrap_angle_scalar(angle: float) -> float:
    """:func:`wrap_angle` of one float in scalar ``math``, for the control loop
    (:mod:`falcon_twin.pointkin`) and its compiled kernels: the same range ``[-pi, pi)``; the
    two agree to rounding (a few 1e-16 rad)."""
    return angle - 2.0 * math.pi * math.floor((angle + math.pi) / (2.0 * math.pi))



class IKResult(NamedTuple):
    """Inverse geometry of a batch of points; angles ``(..., 3)``, flags ``(...)``.

    Rows that no leg can reach are NaN in all angles with ``reachable`` False.
    ``within_limits`` is True where the solution exists and respects every joint range.
    ``leg_reachable`` ``(..., 3)`` tells which legs close; ``leg_within_limits`` likewise.
    """

    theta1: np.ndarray
    theta2: np.ndarray
    theta3: np.ndarray
    reachable: np.ndarray
    within_limits: np.ndarray
    leg_reachable: np.ndarray
    leg_within_limits: np.ndarray


class FKResult(NamedTuple):
    """Forward geometry: ``xyz`` ``(..., 3)`` metres, NaN where ``converged`` ``(...)`` is False."""

    xyz: np.ndarray
    converged: np.ndarray
    iterations: int


def _phi(params: FalconParams) -> tuple[np.ndarray, np.ndarray]:
    phi = np.asarray(params.phi)
    return np.cos(phi), np.sin(phi)


def leg_frame_points(params: FalconParams, xyz) -> np.ndarray:
    """Platform point in each leg frame, ``(..., 3 legs, 3 [u, v, w])`` (eq 8)."""
    xyz = np.asarray(xyz, dtype=float)
    cp, sp = _phi(params)
    x, y, z = xyz[..., None, 0], xyz[..., None, 1], xyz[..., None, 2]
    pu = cp * x + sp * y - params.r  # eq 8
    pv = -sp * x + cp * y + params.pv0  # eq 8
    pw = np.broadcast_to(z, pu.shape)  # eq 8
    return np.stack([pu, pv, pw], axis=-1)


def inverse(params: FalconParams, xyz) -> IKResult:
    """Inverse geometric model (eqs 8-13 with ERRATA E1-E3), batch version.

    Parameters
    ----------
    xyz : array ``(..., 3)``, platform positions in metres (base frame).

    Returns
    -------
    IKResult with ``theta1, theta2, theta3`` ``(..., 3)`` in radians; ``theta1`` uses the
    knee-outward root (ERRATA E3) wrapped to (-pi, pi]. Reachability is decided on the arccos
    arguments, never on NaN (ERRATA E3).
    """
    xyz = np.asarray(xyz, dtype=float)
    if xyz.shape[-1:] != (3,):
        raise ValueError(f"xyz must have shape (..., 3), got {xyz.shape}")
    p = leg_frame_points(params, xyz)
    pu, pv, pw = p[..., 0], p[..., 1], p[..., 2]
    a, b = params.a, params.b
    with np.errstate(invalid="ignore", divide="ignore"):
        arg3 = (pv - params.s) / b  # eq 9
        ok3 = np.abs(arg3) <= 1.0
        th3 = np.arccos(np.where(ok3, arg3, np.nan))  # eq 9
        K = 2.0 * params.d + b * np.sin(th3)  # ERRATA notation, K = 2d + b sin th3
        X = pu + params.c
        rho = np.hypot(X, pw)
        arg1 = (rho**2 + a**2 - K**2) / (2.0 * a * rho)  # ERRATA E3 closed form of eq 12
        ok1 = ok3 & (np.abs(arg1) <= 1.0) & (rho > 0)
        th1 = np.arctan2(pw, X) - np.arccos(np.where(ok1, arg1, np.nan))  # ERRATA E3
        th1 = -wrap_angle(-th1)  # wrap to (-pi, pi] (ERRATA E3)
        th2 = np.arctan2(pw - a * np.sin(th1), X - a * np.cos(th1))  # eq 13 with ERRATA E2
    leg_ok = ok1
    reachable = np.all(leg_ok, axis=-1)
    nan = ~reachable[..., None]
    th1 = np.where(nan, np.nan, th1)
    th2 = np.where(nan, np.nan, th2)
    th3 = np.where(nan, np.nan, th3)
    leg_lim = leg_ok & _within(th1, params.theta1_range) & _within(th3, params.theta3_range)
    rel = wrap_angle(th2 - th1)
    leg_lim &= _within(rel, params.theta2_rel_range)
    within = reachable & np.all(leg_lim, axis=-1)
    return IKResult(th1, th2, th3, reachable, within, leg_ok, leg_lim)


def _within(x: np.ndarray, rng: tuple[float, float]) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return (x >= rng[0]) & (x <= rng[1])


def inverse_point(params: FalconParams, xyz, *, check_limits: bool = True) -> IKResult:
    """Inverse geometry of one point ``(3,)``; raises :class:`UnreachableError` naming the
    leg and the violated condition or limit."""
    xyz = np.asarray(xyz, dtype=float)
    if xyz.shape != (3,):
        raise ValueError(f"xyz must be one point of shape (3,), got {xyz.shape}")
    if not np.all(np.isfinite(xyz)):
        raise ValueError(f"xyz must be finite, got {xyz.tolist()}")
    res = inverse(params, xyz)
    mm = ", ".join(f"{v * 1e3:.3f}" for v in xyz)
    if not res.reachable:
        p = leg_frame_points(params, xyz)
        for i in range(3):
            if res.leg_reachable[i]:
                continue
            pu, pv, pw = p[i]
            arg3 = (pv - params.s) / params.b
            if abs(arg3) > 1:
                raise UnreachableError(
                    f"point ({mm}) mm is unreachable: leg {i + 1} needs |p_v - s| <= b "
                    f"(eq 9), but (p_v - s)/b = {arg3:.4f}"
                )
            raise UnreachableError(
                f"point ({mm}) mm is unreachable: leg {i + 1} cannot close its crank triangle "
                f"(eq 12, arccos argument outside [-1, 1])"
            )
    if check_limits and not res.within_limits:
        rel = wrap_angle(res.theta2 - res.theta1)
        for i in range(3):
            for label, value, rng in (
                ("theta1", res.theta1[i], params.theta1_range),
                ("theta2 - theta1", rel[i], params.theta2_rel_range),
                ("theta3", res.theta3[i], params.theta3_range),
            ):
                if not rng[0] <= value <= rng[1]:
                    raise UnreachableError(
                        f"point ({mm}) mm violates a joint limit: leg {i + 1} {label} = "
                        f"{np.degrees(value):.2f} deg outside "
                        f"[{np.degrees(rng[0]):.1f}, {np.degrees(rng[1]):.1f}] deg"
                    )
    return res


def constraint_matrices(params: FalconParams, ik: IKResult) -> tuple[np.ndarray, np.ndarray]:
    """``A_r`` ``(..., 3, 3)`` and the diagonal of ``B`` ``(..., 3)`` with
    ``A_r p_dot = B th1_dot`` (eqs 18-27, ERRATA E5)."""
    cp, sp = _phi(params)
    s2, c2 = np.sin(ik.theta2), np.cos(ik.theta2)
    s3, c3 = np.sin(ik.theta3), np.cos(ik.theta3)
    A = np.stack(
        [
            c2 * s3 * cp - c3 * sp,  # eq 24
            c2 * s3 * sp + c3 * cp,  # eq 25
            s2 * s3,  # eq 26
        ],
        axis=-1,
    )
    B = params.a * np.sin(ik.theta2 - ik.theta1) * s3  # eq 27
    return A, B


def _solve_J(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    # J = A_r^-1 B (eq 21); B diagonal, so J = A_r^-1 diag(B).
    return np.linalg.solve(A, np.eye(3) * B[..., None, :])


def forward(
    params: FalconParams,
    theta1,
    guess=None,
    *,
    tol: float = 1e-13,
    max_iter: int = 60,
    max_step: float = 0.02,
    continuation_steps: int = 12,
) -> FKResult:
    """Forward geometry by damped Newton on the inverse model (ERRATA, forward geometry).

    Parameters
    ----------
    theta1 : array ``(..., 3)``, actuated angles in radians.
    guess : array ``(..., 3)`` or ``(3,)``, starting positions in metres; defaults to
        :func:`default_guess`, the home point in the working assembly mode (for a design
        without one, ``(0, 0, a/2 + 0.6 b)``). The assembly
        mode of the guess (sign of ``det A_r``) is held: an iterate may not change that sign.
    tol : residual on theta1 (radians) for convergence.
    continuation_steps : rows that fail from the guess are retried by continuation, walking
        the actuated angles from the guess's angles to the target in this many Newton solves
        (then four times as many for rows that still fail).

    Returns
    -------
    FKResult: positions (NaN where not converged), the per-row ``converged`` flag, and the
    largest number of Newton iterations used.
    """
    th = np.asarray(theta1, dtype=float)
    if th.shape[-1:] != (3,):
        raise ValueError(f"theta1 must have shape (..., 3), got {th.shape}")
    batch = th.shape[:-1]
    th = th.reshape(-1, 3)
    p0 = np.empty_like(th)
    p0[:] = _start(params) if guess is None else np.broadcast_to(
        np.asarray(guess, dtype=float), batch + (3,)
    ).reshape(-1, 3)
    ik0 = inverse(params, p0)
    A0, _ = constraint_matrices(params, ik0)
    sign0 = np.sign(np.linalg.det(np.where(ik0.reachable[:, None, None], A0, np.eye(3))))
    ok = np.all(np.isfinite(th), axis=-1) & ik0.reachable
    p, converged, iters = _newton(params, th, p0, sign0, ok, tol, max_iter, max_step)
    for n_steps in (continuation_steps, 4 * continuation_steps):
        retry = np.flatnonzero(ok & ~converged)
        if retry.size == 0 or n_steps <= 0:
            break
        th_start = ik0.theta1[retry]
        pr = p0[retry].copy()
        alive = np.ones(retry.size, dtype=bool)
        for k in range(1, n_steps + 1):
            target = th_start + wrap_angle(th[retry] - th_start) * (k / n_steps)
            pr, conv_k, it_k = _newton(
                params, target, pr, sign0[retry], alive, tol, max_iter, max_step
            )
            alive &= conv_k
            iters = max(iters, it_k)
        p[retry] = pr
        converged[retry] = alive
    xyz = np.where(converged[:, None], p, np.nan)
    return FKResult(xyz.reshape(batch + (3,)), converged.reshape(batch), iters)


def _newton(params, th, p_start, sign0, active, tol, max_iter, max_step):
    """Damped Newton iterations ``p <- p + J (th - th1(p))`` (eq 21) on the rows in ``active``,
    backtracking so that every iterate is reachable and keeps the sign of det A_r."""
    p = p_start.copy()
    active = active.copy()
    converged = np.zeros(len(th), dtype=bool)
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        ik = inverse(params, p[idx])
        res = wrap_angle(th[idx] - ik.theta1)
        done = np.max(np.abs(res), axis=-1) < tol
        converged[idx[done]] = True
        active[idx[done]] = False
        keep = ~done
        if not keep.any():
            break
        A, B = constraint_matrices(params, ik)
        idx, res, A, B = idx[keep], res[keep], A[keep], B[keep]
        step = np.einsum("nij,nj->ni", _solve_J(A, B), res)  # dp = J dth (eq 21)
        norm = np.linalg.norm(step, axis=-1, keepdims=True)
        step *= np.minimum(1.0, max_step / np.maximum(norm, 1e-300))
        good = np.zeros(idx.size, dtype=bool)
        for _ in range(20):
            ikt = inverse(params, p[idx] + step)
            At, _ = constraint_matrices(params, ikt)
            det = np.linalg.det(np.where(ikt.reachable[:, None, None], At, np.eye(3)))
            good = ikt.reachable & (np.sign(det) == sign0[idx])
            if good.all():
                break
            step[~good] *= 0.5
        p[idx[good]] += step[good]
        active[idx[~good]] = False  # no admissible step: it would leave the workspace or mode
    return p, converged, it


def default_guess(params: FalconParams) -> np.ndarray:
    """The starting point of :func:`forward`: the design's home point (3,) m, the midpoint of
    the longest stretch of the axis ``(0, 0, z)`` where the legs close within their joint
    ranges in the working assembly mode (the sign of ``det A_r``, eqs 22-26, of the largest
    ``|det A_r|`` on the axis) with ``|det A_r| >= 0.05``. It is
    :func:`falcon_twin.workspace.home_position` and the keyframe of the generated model, so
    ``forward`` of the home angles returns the home. Raises ``ValueError`` when the axis has no
    such point."""
    return np.array(_home_point(params))


@functools.lru_cache(maxsize=256)
def _home_point(params: FalconParams) -> tuple[float, float, float]:
    reach = params.a + params.b + 2 * params.d
    z = np.linspace(1e-4, 2.0 * reach, 801)
    pts = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=-1)
    ok = inverse(params, pts).within_limits
    if not np.any(ok):
        raise ValueError(
            f"no usable point on the z axis for parameters {params.name!r}: the legs cannot "
            "reach the axis within their joint limits (check a, b, d, r, pv0 and the ranges)"
        )
    det = det_Ar(params, pts)
    sign = np.sign(det[ok][np.argmax(np.abs(det[ok]))])  # the working mode (eqs 22-26)
    good = ok & (np.sign(det) == sign) & (np.abs(det) >= HOME_DET_MARGIN)
    if not np.any(good):
        raise ValueError(
            f"the z axis of parameters {params.name!r} is everywhere within {HOME_DET_MARGIN} "
            "of a parallel singularity (|det A_r| small): no usable home point"
        )
    idx = np.flatnonzero(good)  # midpoint of the longest run of usable points
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    run = max(runs, key=len)
    return tuple(float(v) for v in pts[run[len(run) // 2]])


def _start(params: FalconParams) -> np.ndarray:
    """:func:`default_guess`, or for a design without a home point a point on the axis in front
    of the base, ``(0, 0, a/2 + 0.6 b)``."""
    try:
        return default_guess(params)
    except ValueError:
        return np.array([0.0, 0.0, 0.5 * params.a + 0.6 * params.b])


#: singularity margin on |det A_r| of the home point (the usable workspace's, eqs 22-26)
HOME_DET_MARGIN = 0.05


def forward_point(params: FalconParams, theta1, guess=None) -> np.ndarray:
    """Forward geometry of one set of actuated angles ``(3,)``; raises
    :class:`NotConvergedError` instead of returning a wrong position."""
    th = np.asarray(theta1, dtype=float)
    if th.shape != (3,):
        raise ValueError(f"theta1 must be one set of three angles, got shape {th.shape}")
    if not np.all(np.isfinite(th)):
        raise ValueError(f"theta1 must be finite, got {th.tolist()}")
    res = forward(params, th, guess)
    if not res.converged:
        deg = ", ".join(f"{v:.3f}" for v in np.degrees(th))
        raise NotConvergedError(
            f"forward geometry did not converge for theta1 = ({deg}) deg: no assembled "
            "configuration in the guess's assembly mode was found (pass a closer guess)"
        )
    return res.xyz


def _ik_at(params: FalconParams, theta1, xyz) -> tuple[IKResult, np.ndarray]:
    if xyz is None:
        fk = forward(params, theta1)
        xyz = fk.xyz
    return inverse(params, xyz), np.asarray(xyz, dtype=float)


def jacobian(params: FalconParams, theta1=None, *, xyz=None) -> np.ndarray:
    """Jacobian ``J`` ``(..., 3, 3)`` with ``p_dot = J th1_dot`` (eq 21, ERRATA E5), m/rad.

    Give ``theta1`` ``(..., 3)`` (forward geometry is solved) or the platform positions ``xyz``
    directly; NaN where the configuration does not exist.
    """
    ik, _ = _ik_at(params, theta1, xyz)
    A, B = constraint_matrices(params, ik)
    bad = ~ik.reachable
    A = np.where(bad[..., None, None], np.eye(3), A)
    J = _solve_J(A, B)
    return np.where(bad[..., None, None], np.nan, J)


def passive_rates(params: FalconParams, ik: IKResult, J: np.ndarray, theta1_dot) -> tuple:
    """Passive joint rates ``(th2_dot, th3_dot)``, each ``(..., 3)`` (ERRATA E8)."""
    th1_dot = np.asarray(theta1_dot, dtype=float)
    p_dot = np.einsum("...ij,...j->...i", J, th1_dot)
    cp, sp = _phi(params)
    qu = cp * p_dot[..., None, 0] + sp * p_dot[..., None, 1]  # eq 19
    qv = -sp * p_dot[..., None, 0] + cp * p_dot[..., None, 1]  # eq 19
    qw = p_dot[..., None, 2]  # eq 19
    s2, c2 = np.sin(ik.theta2), np.cos(ik.theta2)
    s3 = np.sin(ik.theta3)
    K = 2.0 * params.d + params.b * s3
    th3_dot = -qv / (params.b * s3)  # eq 17
    th2_dot = (-s2 * qu + c2 * qw - params.a * np.cos(ik.theta1 - ik.theta2) * th1_dot) / K  # E8
    return th2_dot, th3_dot


def jacobian_dot(params: FalconParams, theta1=None, theta1_dot=None, *, xyz=None) -> np.ndarray:
    """Time derivative of the Jacobian, ``(..., 3, 3)``, 1/s * m/rad (eq 32 with ERRATA E8):
    ``J_dot = A_r^-1 (B_dot - A_r_dot J)``."""
    if theta1_dot is None:
        raise ValueError("jacobian_dot needs theta1_dot")
    ik, _ = _ik_at(params, theta1, xyz)
    A, B = constraint_matrices(params, ik)
    J = _solve_J(A, B)
    th1_dot = np.asarray(theta1_dot, dtype=float)
    th2_dot, th3_dot = passive_rates(params, ik, J, th1_dot)
    cp, sp = _phi(params)
    s2, c2 = np.sin(ik.theta2), np.cos(ik.theta2)
    s3, c3 = np.sin(ik.theta3), np.cos(ik.theta3)
    common = -s2 * s3 * th2_dot + c2 * c3 * th3_dot
    A_dot = np.stack(
        [
            common * cp + s3 * th3_dot * sp,  # ERRATA E8, A_i1_dot
            common * sp - s3 * th3_dot * cp,  # ERRATA E8, A_i2_dot
            c2 * s3 * th2_dot + s2 * c3 * th3_dot,  # ERRATA E8, A_i3_dot
        ],
        axis=-1,
    )
    d21 = ik.theta2 - ik.theta1
    B_dot = params.a * (
        np.cos(d21) * (th2_dot - th1_dot) * s3 + np.sin(d21) * c3 * th3_dot
    )  # ERRATA E8, B_i_dot
    rhs = np.eye(3) * B_dot[..., None, :] - A_dot @ J
    return np.linalg.solve(A, rhs)  # ERRATA E8


def manipulability(J: np.ndarray) -> np.ndarray:
    """Yoshikawa manipulability ``w = sqrt(det(J J^T))`` (eq 44, ERRATA E9), ``(...)``."""
    return np.sqrt(np.abs(np.linalg.det(J @ np.swapaxes(J, -1, -2))))  # eq 44


def condition_number(J: np.ndarray) -> np.ndarray:
    """2-norm condition number of ``J`` ``(...)``; infinite at a singularity."""
    sv = np.linalg.svd(J, compute_uv=False)
    with np.errstate(divide="ignore"):
        return sv[..., 0] / sv[..., -1]


def det_Ar(params: FalconParams, xyz) -> np.ndarray:
    """``det A_r`` ``(...)`` at platform positions (eqs 22-26); zero at a parallel singularity.
    NaN where the point is unreachable."""
    ik = inverse(params, xyz)
    A, _ = constraint_matrices(params, ik)
    det = np.linalg.det(np.where(ik.reachable[..., None, None], A, np.eye(3)))
    return np.where(ik.reachable, det, np.nan)

"""Compiled per-period kernels of the controller math (numba), the fast path of the control loop.

The readable references are the plain classes: :class:`~falcon_twin.pointkin.
PointKinematics` (IGM, ``A_r``, ``B``, forward geometry by Newton, gravity),
:class:`~falcon_twin.control.velocity_loop.VelocityEstimator`, :class:`~falcon_twin.control.pid.
PID`, :mod:`falcon_twin.control.drive` and the pass-through test of :class:`~falcon_twin.control.
safety.SafetyLayer`. Each kernel repeats their arithmetic in the same order on scalars, so one
control period costs a few microseconds instead of the numpy overhead of many small calls;
``tests/test_control_fast.py`` checks every kernel and the controllers' fast paths against the
references on recorded inputs (per-period outputs within 1e-9).

The kernels work in place on small float arrays owned by the plain objects (the PID's packed
state, the estimator's ring buffer, the platform estimator's ``xyz`` and ``jacobian``), so the
plain and the fast path share one state and can be mixed period by period. What only the plain
code does (a safety intervention and its report, forward geometry from scratch when Newton
fails, an error message) stays there: a kernel returns a status and the caller falls back.

Packed constants (float64 vectors, built by the ``pack_*`` functions):

* kinematics ``K`` (:func:`pack_kinematics`): ``r, pv0, s, b, d, a, c, cos phi_i (3),
  sin phi_i (3), m_a, m_b, m_p``;
* drive ``D`` (:func:`pack_drive`): ``n, k_t, R_m, V, i_max``;
* safety ``Z`` (:func:`pack_safety`): ``estop_velocity, joint_velocity_limit, duty_limit,
  torque_limit, fixture kind (0 none, 1 sphere, 2 box), estop_margin, then the sphere's centre
  and radius or the box's low and high corners``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from falcon_twin.kinematics import wrap_angle_scalar
from falcon_twin.params import FalconParams
from falcon_twin.regions import Box, Sphere

__all__ = [
    "pack_kinematics",
    "pack_drive",
    "pack_safety",
    "inverse",
    "track",
    "gravity",
    "estimator_update",
    "pid_update",
    "torque_to_duty",
    "safety_passes",
    "haptic_act",
    "haptic_period",
    "haptic_step",
    "pack_haptic",
    "guidance_act",
]

_jit = numba.njit(cache=True, nogil=True)


def pack_kinematics(params: FalconParams) -> np.ndarray:
    """``K`` (16,) of the module docstring."""
    p = params
    return np.array([p.r, p.pv0, p.s, p.b, p.d, p.a, p.c,
                     *(math.cos(v) for v in p.phi), *(math.sin(v) for v in p.phi),
                     p.m_a, p.m_b, p.m_p], dtype=float)


def pack_drive(params: FalconParams) -> np.ndarray:
    """``D`` (5,) of the module docstring."""
    p = params
    return np.array([p.cable_ratio, p.k_t, p.R_m, p.supply_voltage, p.i_max], dtype=float)


def pack_safety(safety) -> np.ndarray:
    """``Z`` of the module docstring for a :class:`~falcon_twin.control.safety.SafetyLayer`;
    None when its fixture is of a kind the kernel does not know (then the plain layer runs)."""
    cfg = safety.config
    head = [cfg.estop_velocity, cfg.joint_velocity_limit, cfg.duty_limit, safety.torque_limit]
    f = cfg.fixture
    if f is None:
        return np.array([*head, 0.0, cfg.estop_margin, 0, 0, 0, 0, 0, 0], dtype=float)
    if type(f) is Sphere:
        return np.array([*head, 1.0, cfg.estop_margin, *f.center, f.radius, 0, 0],
                        dtype=float)
    if type(f) is Box:
        return np.array([*head, 2.0, cfg.estop_margin, *f.low, *f.high], dtype=float)
    return None


_wrap = _jit(wrap_angle_scalar)  # the package's one angle wrap, [-pi, pi)


@_jit
def inverse(K, x, y, z, th1, A, B):
    """IGM of one point (eqs 8-13, ERRATA E1-E3) with ``A_r`` (eqs 24-26) and ``B`` (eq 27)
    written into ``th1`` (3,), ``A`` (3, 3), ``B`` (3,); False where a leg cannot close.
    Reference: :meth:`PointKinematics.inverse`."""
    r, pv0, s, b, d, a, c = K[0], K[1], K[2], K[3], K[4], K[5], K[6]
    for i in range(3):
        cp, sp = K[7 + i], K[10 + i]
        pu = cp * x + sp * y - r  # eq 8
        pv = -sp * x + cp * y + pv0  # eq 8
        arg3 = (pv - s) / b  # eq 9
        if not -1.0 <= arg3 <= 1.0:
            return False
        th3 = math.acos(arg3)
        s3, c3 = math.sin(th3), arg3
        KK = 2.0 * d + b * s3
        X = pu + c
        rho = math.hypot(X, z)
        if rho == 0.0:
            return False
        arg1 = (rho * rho + a * a - KK * KK) / (2.0 * a * rho)  # ERRATA E3
        if not -1.0 <= arg1 <= 1.0:
            return False
        t1 = _wrap(math.atan2(z, X) - math.acos(arg1))  # ERRATA E3, wrapped
        t2 = math.atan2(z - a * math.sin(t1), X - a * math.cos(t1))  # eq 13, E2
        s2, c2 = math.sin(t2), math.cos(t2)
        A[i, 0] = c2 * s3 * cp - c3 * sp  # eq 24
        A[i, 1] = c2 * s3 * sp + c3 * cp  # eq 25
        A[i, 2] = s2 * s3  # eq 26
        B[i] = a * math.sin(t2 - t1) * s3  # eq 27
        th1[i] = t1
    return True


@_jit
def _inv3(A, inv):
    """Cofactor inverse of ``A`` into ``inv``; returns ``det A`` (0: singular, ``inv`` unset).
    Same order of operations as :meth:`PointKinematics._inv`."""
    det = (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
           - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
           + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
    if det == 0.0:
        return 0.0
    for r in range(3):
        for c in range(3):
            r1 = 1 if c == 0 else 0
            r2 = 1 if c == 2 else 2
            c1 = 1 if r == 0 else 0
            c2 = 1 if r == 2 else 2
            cof = A[r1, c1] * A[r2, c2] - A[r1, c2] * A[r2, c1]
            sign = 1.0 if (r + c) % 2 == 0 else -1.0
            inv[r, c] = sign * cof / det
    return det


@_jit
def track(K, theta1, xyz, J, tol, max_iter):
    """Forward geometry by Newton from ``xyz`` (ERRATA, forward geometry; step ``J d``, eq 21):
    on success ``xyz`` (3,) and ``J`` (3, 3) are overwritten and True returned; on failure
    (unreachable, singular, assembly mode changed, not converged) both are left as they were.
    Reference: :meth:`PointKinematics.track`."""
    return _track(K, theta1, xyz, J, tol, max_iter, np.empty(_SCRATCH))


@_jit
def _track(K, theta1, xyz, J, tol, max_iter, W):
    """:func:`track` with its work arrays in ``W`` (at least 27 floats; no allocation)."""
    th, A, B = W[0:3], W[3:12].reshape((3, 3)), W[12:15]
    inv, d = W[15:24].reshape((3, 3)), W[24:27]
    x0, x1, x2 = xyz[0], xyz[1], xyz[2]
    if not inverse(K, x0, x1, x2, th, A, B):
        return False
    det0 = _inv3(A, inv)
    if det0 == 0.0:
        return False
    converged = False
    for _ in range(max_iter):
        m = 0.0
        for i in range(3):
            d[i] = _wrap(theta1[i] - th[i])
            m = max(m, abs(d[i]))
        if m < tol:
            converged = True
            break
        s0 = inv[0, 0] * B[0] * d[0] + inv[0, 1] * B[1] * d[1] + inv[0, 2] * B[2] * d[2]
        s1 = inv[1, 0] * B[0] * d[0] + inv[1, 1] * B[1] * d[1] + inv[1, 2] * B[2] * d[2]
        s2 = inv[2, 0] * B[0] * d[0] + inv[2, 1] * B[1] * d[1] + inv[2, 2] * B[2] * d[2]
        x0, x1, x2 = x0 + s0, x1 + s1, x2 + s2  # eq 21
        if not inverse(K, x0, x1, x2, th, A, B):
            return False
        det = _inv3(A, inv)
        if det == 0.0 or det * det0 <= 0.0:
            return False
    if not converged:
        m = 0.0
        for i in range(3):
            m = max(m, abs(_wrap(theta1[i] - th[i])))
        if m >= max(tol, 1e-9):
            return False
    xyz[0], xyz[1], xyz[2] = x0, x1, x2
    for r in range(3):
        for c in range(3):
            J[r, c] = inv[r, c] * B[c]  # J = A_r^-1 B (eq 21, ERRATA E5)
    return True


@_jit
def gravity(K, xyz, g, G):
    """Gravity torques (eq 42 with ERRATA) for the gravity vector ``g`` (3,) m/s^2 of the
    base frame into ``G`` (3,); False if unreachable. Along ``(0, 0, -g)``:
    ``a g (m_a/2 + m_b) cos th1_i + m_p g (J^T e_z)_i``. Reference:
    :meth:`PointKinematics.gravity`."""
    return _gravity(K, xyz, g[0], g[1], g[2], G, np.empty(_SCRATCH))


@_jit
def _gravity(K, xyz, gx, gy, gz, G, W):
    """:func:`gravity` for the vector ``(gx, gy, gz)``, with its work arrays in ``W`` (at
    least 24 floats)."""
    th, A, B, inv = W[0:3], W[3:12].reshape((3, 3)), W[12:15], W[15:24].reshape((3, 3))
    if not inverse(K, xyz[0], xyz[1], xyz[2], th, A, B):
        return False
    if _inv3(A, inv) == 0.0:
        return False
    g = -gz
    crank = K[5] * g * (0.5 * K[13] + K[14])  # eq 42, first term, along -z
    for i in range(3):
        G[i] = crank * math.cos(th[i]) + K[15] * g * inv[2, i] * B[i]  # eq 42
    if gx != 0.0 or gy != 0.0:  # the base-plane components (none: the -z figures as they were)
        crank_xy = K[5] * (0.5 * K[13] + K[14])  # eq 42, first term, in the base plane
        for i in range(3):
            # crank tip moves on R(phi)^T (-sin th1, 0, cos th1) (eqs 5, 7, 8); -m_p (J^T g)_i
            G[i] += (crank_xy * math.sin(th[i]) * (K[7 + i] * gx + K[10 + i] * gy)
                     - K[15] * (gx * inv[0, i] + gy * inv[1, i]) * B[i])  # eq 42
    return True


@_jit
def estimator_update(hist, meta, velocity, counts, cpr, dt, tau):
    """:meth:`VelocityEstimator.update` (Fig 20: windowed difference, then a first-order
    low-pass) on its ring buffer ``hist`` (window + 1, 3) and ``meta`` (count, head);
    ``velocity`` (3,) is updated in place."""
    size = hist.shape[0]
    head = (meta[1] + 1) % size
    for i in range(3):
        hist[head, i] = 0.0 + counts[i] / cpr  # Fig 20, encodersToAngles
    meta[1] = head
    if meta[0] < size:
        meta[0] += 1
    k = meta[0] - 1
    if k == 0:
        return
    old = (head - k) % size
    alpha = dt / (tau + dt)
    for i in range(3):
        raw = (hist[head, i] - hist[old, i]) / (k * dt)  # Fig 20, discrete derivative
        velocity[i] = velocity[i] + alpha * (raw - velocity[i])  # first-order low-pass


@_jit
def pid_update(gains, state, modes, r, y, ff, out):
    """:meth:`PID.update` over 3 channels. ``gains`` (7, 3): kp, ki, kd, setpoint weight,
    low, high, tracking gain; ``modes``: derivative filter T_f, dt, anti-windup (0 clamp,
    1 back-calculation, 2 none), derivative on (0 measurement, 1 error); ``state`` (8, 3) the
    PID's packed state (see :class:`PID`). Writes the limited output into ``out``."""
    tf, dt = modes[0], modes[1]
    aw, don = int(modes[2]), int(modes[3])
    has_last = state[7, 0] != 0.0
    for i in range(3):
        kp, ki, kd, b = gains[0, i], gains[1, i], gains[2, i], gains[3, i]
        low, high, kt = gains[4, i], gains[5, i], gains[6, i]
        e = r[i] - y[i]
        p_err = b * r[i] - y[i]
        signal = -y[i] if don == 0 else e
        if has_last:
            state[1, i] = (tf * state[1, i] + kd * (signal - state[2, i])) / (tf + dt)
        state[2, i] = signal
        u = kp * p_err + state[0, i] + state[1, i] + ff[i]
        u_sat = min(max(u, low), high)
        state[6, i] = 1.0 if u_sat != u else 0.0
        step = ki * dt * e  # forward-Euler integral
        if aw == 0:
            pushing = (u > high and e > 0) or (u < low and e < 0)
            state[0, i] = state[0, i] + (0.0 if pushing else step)
        elif aw == 1:
            state[0, i] = state[0, i] + step + kt * dt * (u_sat - u)
        else:
            state[0, i] = state[0, i] + step
        state[3, i] = e
        state[4, i] = p_err
        state[5, i] = u_sat
        out[i] = u_sat
    state[7, :] = 1.0


@_jit
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@_jit
def torque_to_duty(D, tau, w, duty):
    """:func:`falcon_twin.control.drive.torque_to_duty` (thesis 5.2, inverted) into ``duty``."""
    n, kt, R, V, imax = D[0], D[1], D[2], D[3], D[4]
    lim = n * kt * imax
    for i in range(3):
        t = _clip(tau[i], -lim, lim)
        cur = t / (n * kt)  # tau = n k_t i
        duty[i] = _clip((R * cur) / V + kt * n * w[i] / V, -1.0, 1.0)


@_jit
def _joint_torque(D, duty, w):
    """:func:`falcon_twin.motor.joint_torque` of one motor (thesis 5.2)."""
    n, kt, R, V, imax = D[0], D[1], D[2], D[3], D[4]
    cur = (_clip(duty, -1.0, 1.0) * V - kt * (n * w)) / R  # V = R i + k_e omega (5.2)
    return n * (kt * _clip(cur, -imax, imax))


@_jit
def safety_passes(Z, D, duty, w, xyz, has_xyz):
    """True when :meth:`SafetyLayer.duty` would return ``duty`` unchanged and report nothing
    (no emergency stop, no clipping); False when the plain layer must decide. ``xyz`` is the
    measured platform position (``has_xyz`` False: unknown, NaN in the plain call)."""
    est_v, jvl, duty_limit, tlim, kind = Z[0], Z[1], Z[2], Z[3], Z[4]
    for i in range(3):
        if not (math.isfinite(duty[i]) and math.isfinite(w[i])):
            return False
        if abs(w[i]) > est_v:
            return False
    if kind != 0.0:
        if not has_xyz:
            return False
        if kind == 1.0:  # sphere: outward normals from the surface on (plain: n >= radius)
            d0, d1, d2 = xyz[0] - Z[6], xyz[1] - Z[7], xyz[2] - Z[8]
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) >= Z[9]:
                return False
        else:  # box: a face touched or passed
            for i in range(3):
                if xyz[i] >= Z[9 + i] or xyz[i] <= Z[6 + i]:
                    return False
    for i in range(3):
        tau = _joint_torque(D, duty[i], w[i])
        if abs(w[i]) > jvl and tau * w[i] > 0:
            return False
        if abs(tau) > tlim * (1 + 1e-12):
            return False
        if abs(duty[i]) > duty_limit:
            return False
    return True


@_jit
def haptic_act(K, D, Z, C, gains, pid_state, pid_modes, x_ref, v_ref, x, J, w, th, ok, row):
    """:func:`_haptic_act` with its own work arrays."""
    return _haptic_act(K, D, Z, C, gains, pid_state, pid_modes, x_ref, v_ref, x, J, w, th, ok,
                       row, np.empty(_SCRATCH))


@_jit
def _haptic_act(K, D, Z, C, gains, pid_state, pid_modes, x_ref, v_ref, x, J, w, th, ok, row,
                W):
    """The force law of :meth:`HapticController.update` after the estimate (Fig 18, 6.2):
    ``v = J w`` (eq 21), the PID on ``x* - x`` with ``K_d (v* - v)`` (or ``-K_d v``) as
    feed-forward, ``|F|`` saturated, ``tau = J^T F`` (eq 21, ERRATA E5) plus ``G`` (eq 42)
    when asked, clipped, the duty of the drive model (thesis 5.2, inverted), and the safety
    pass-through test. ``C``: kd (3), force limit, torque limit, gravity compensation (0/1),
    derivative on error (0/1), the gravity vector (3, m/s^2). Writes the telemetry ``row``:
    x_ref, v_ref, x_est, force, tau, theta1_dot_est, theta1_est (``th``) (3 each), then the
    duty (3). Returns 0 when the safety layer passes the duty unchanged, 1 when the plain
    layer must decide, 2 when the PID's inputs are not finite (the plain PID raises)."""
    v, ff, F, tau, G = W[27:30], W[30:33], W[33:36], W[36:39], W[39:42]
    for r in range(3):
        v[r] = J[r, 0] * w[0] + J[r, 1] * w[1] + J[r, 2] * w[2]  # eq 21
    for i in range(3):
        if C[6] != 0.0:
            ff[i] = C[i] * (v_ref[i] - v[i])
        else:
            ff[i] = -C[i] * v[i]
        if not (math.isfinite(x_ref[i]) and math.isfinite(x[i]) and math.isfinite(ff[i])):
            return 2
    pid_update(gains, pid_state, pid_modes, x_ref, x, ff, F)  # Fig 18 (+ D and I, 6.2)
    flim = C[3]
    norm = math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2])
    if norm > flim:
        s = flim / norm
        for i in range(3):
            F[i] = F[i] * s
    for c in range(3):
        tau[c] = J[0, c] * F[0] + J[1, c] * F[1] + J[2, c] * F[2]  # tau = J^T F (eq 21, E5)
    if C[5] != 0.0:
        if _gravity(K, x, C[7], C[8], C[9], G, W):  # eq 42
            for i in range(3):
                tau[i] = tau[i] + G[i]
    tl = C[4]
    for i in range(3):
        tau[i] = _clip(tau[i], -tl, tl)
    duty = row[21:24]
    torque_to_duty(D, tau, w, duty)  # thesis 5.2, inverted
    for i in range(3):
        row[i] = x_ref[i]
        row[3 + i] = v_ref[i]
        row[6 + i] = x[i]
        row[9 + i] = F[i]
        row[12 + i] = tau[i]
        row[15 + i] = w[i]
        row[18 + i] = th[i]
    return 0 if safety_passes(Z, D, duty, w, x, ok) else 1


@_jit
def guidance_act(K, D, Z, C, x, J, w, F, ok, row):
    """The torque path of :meth:`GuidanceController.update` after the fixture force ``F``:
    gravity compensation (eq 42) plus friction compensation (viscous ``n^2 c_d w`` and dry
    ``n f_c tanh(w / w_s)``, thesis 5.2), clipped to the torque limit; ``tau_fix = J^T F``
    (eq 21, ERRATA E5) scaled as a whole into the headroom; the duty of the drive model and the
    safety pass-through test. ``C``: torque limit, gravity compensation (0/1), friction gain,
    c_d, f_c, w_s, the gravity vector (3, m/s^2). Writes ``row``: tau (3), force_rendered
    (3), duty (3), scale. Returns 0 when the safety layer passes the duty, 1 when the plain
    layer must decide, 3 when the fast gravity is unreachable here (the plain path uses the
    batch dynamics)."""
    tl = C[0]
    comp = np.zeros(3)
    if C[1] != 0.0:
        G = np.empty(3)
        if not gravity(K, x, C[6:9], G):  # eq 42 (ERRATA)
            return 3
        for i in range(3):
            comp[i] = comp[i] + G[i]
    if C[2] > 0.0:
        n = D[0]
        for i in range(3):
            fr = n ** 2 * C[3] * w[i] + n * C[4] * math.tanh(w[i] / C[5])
            comp[i] = comp[i] + C[2] * fr
    fix = np.empty(3)
    for c in range(3):
        comp[c] = _clip(comp[c], -tl, tl)
        fix[c] = J[0, c] * F[0] + J[1, c] * F[1] + J[2, c] * F[2]  # tau = J^T F (eq 21)
    s = 1.0  # largest s in [0, 1] with |comp + s fix| <= limit on every joint
    for i in range(3):
        if fix[i] > 0:
            s = min(s, (tl - comp[i]) / fix[i])
        elif fix[i] < 0:
            s = min(s, (-tl - comp[i]) / fix[i])
    s = min(max(s, 0.0), 1.0)
    tau = row[0:3]
    for i in range(3):
        tau[i] = comp[i] + s * fix[i]
        row[3 + i] = s * F[i]
    duty = row[6:9]
    torque_to_duty(D, tau, w, duty)  # thesis 5.2, inverted
    row[9] = s
    return 0 if safety_passes(Z, D, duty, w, x, ok) else 1


#: floats of the work array the kernels use instead of allocating
_SCRATCH = 42
#: offsets of the packed constants of :func:`haptic_period` (:func:`pack_haptic`)
_K, _D, _Z, _C, _G, _M, _E, _T, _P = 0, 16, 21, 33, 43, 64, 68, 72, 74


def pack_haptic(K, D, Z, C, gains, modes, est, table=(1e-3, 1e-9)) -> np.ndarray:
    """The constants of :func:`haptic_period` in one vector: ``K`` (16), ``D`` (5), ``Z``
    (12), ``C`` (10), the PID's ``gains`` (7, 3) and ``modes`` (4), ``est`` (4), the reference
    table's period and time tolerance (2, :func:`haptic_step`)."""
    P = np.concatenate([K, D, Z, C, np.asarray(gains).reshape(-1), modes, est,
                        table]).astype(float)
    if P.shape != (_P,):
        raise ValueError(f"packed haptic constants must hold {_P} values, got {P.shape}")
    return P


@_jit
def haptic_period(P, pid_state, hist, meta, velocity, counts, theta, x_ref, v_ref, xyz, J, row,
                  W):
    """One period of :meth:`HapticController.update` in one call: the count estimator
    (:func:`estimator_update`, skipped when ``est[3]`` is 0: ``velocity`` then holds the
    observer's rates), forward geometry (:func:`track`) and :func:`haptic_act`. ``P``: the
    constants of :func:`pack_haptic` (``est``: counts per radian, dt, tau, use the estimator);
    ``W``: a work array of ``_SCRATCH`` floats. Returns :func:`haptic_act`'s status, or 3 when
    Newton failed (the estimator has run; the caller retries the geometry plainly and calls
    :func:`haptic_act`)."""
    K, D, Z, C = P[_K:_D], P[_D:_Z], P[_Z:_C], P[_C:_G]
    gains, modes, est = P[_G:_M].reshape((7, 3)), P[_M:_E], P[_E:_T]
    if est[3] != 0.0:
        estimator_update(hist, meta, velocity, counts, est[0], est[1], est[2])
    if not _track(K, theta, xyz, J, 1e-12, 8, W):
        return 3
    return _haptic_act(K, D, Z, C, gains, pid_state, modes, x_ref, v_ref, xyz, J, velocity,
                       theta, True, row, W)


@_jit
def haptic_step(P, tx, tv, tok, t, pid_state, hist, meta, velocity, counts, theta, xyz, J,
                row, W):
    """:func:`haptic_period` with the reference read from a :class:`~falcon_twin.control.
    trajectory.PeriodTable` (``tx``, ``tv`` its rows, ``tok`` the rows usable as they are) at
    time ``t``: returns 4, having changed nothing, when ``t`` is off the table's grid, beyond
    it, or on a row it does not vouch for (the caller then takes the plain way)."""
    dt, tol = P[_T], P[_T + 1]
    if not t >= 0.0:
        return 4
    k = int(math.floor(t / dt + 0.5))
    if k >= tx.shape[0] or abs(t - k * dt) > tol or not tok[k]:
        return 4
    return haptic_period(P, pid_state, hist, meta, velocity, counts, theta, tx[k], tv[k], xyz,
                         J, row, W)

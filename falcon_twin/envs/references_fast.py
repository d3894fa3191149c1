"""The compiled path of :mod:`falcon_twin.envs.references`: the same references, drawn from the
same generator calls in the same order, checked and evaluated by numba.

:mod:`falcon_twin.envs.references` stays the readable reference (``Trajectory`` objects, the
plain :func:`~falcon_twin.workspace.usable`); :class:`FastReferences` draws what
:func:`~falcon_twin.envs.references.make_reference` draws (with its default keywords) and
returns a :class:`CompiledReference`, a ``Trajectory`` whose values equal the plain one's.

What does not depend on the draw is computed once, with the plain code, on the time grids the
environments use (the usable check's 50 samples per second, the step times ``k dt``): which
piece of a sequence a time falls in, the time within that piece, and the minimum-jerk shape
``10 s^3 - 15 s^4 + 6 s^5`` and its rate at that time (numpy's ``power`` and libm's ``pow``
round differently, so the powers are numpy's). What depends on the draw (sines and cosines,
which numba and numpy take from the same C library here, sums and products in the plain
code's order) runs compiled. ``tests/test_envs_vec.py`` compares draws of both paths.

:func:`~falcon_twin.workspace.usable` point by point (:class:`FastUsable`) lives here too: the
check of every draw runs on it.

The generator calls themselves are NumPy's when the bit generator is not PCG64; on a PCG64
generator (``default_rng``, gymnasium's seeding) they run compiled on the generator's own
state (:func:`state_address`): NumPy's C functions of PCG64 through ctypes with the arithmetic
of NumPy's distributions (``uniform``, ``integers`` below 2**32, ``normal`` by NumPy's
ziggurat on its tables), so the values and the generator's state after them are NumPy's
(``tests/test_envs_vec.py`` compares them over many seeds). :func:`draw_kinds` draws the
family and an ellipse or random reference of many robots in one call; a point-to-point draw
keeps NumPy's cube root (``u ** (1/3)``: NumPy's SIMD power and the C library's ``pow`` round
differently).
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba.np.random import _constants as _zig

from falcon_twin import kinematics, workspace
from falcon_twin.control.trajectory import Dwell, MinimumJerk, Sequence, Trajectory
from falcon_twin.envs import references as plain
from falcon_twin.envs.references import (
    DEFAULT_RADIUS,
    FAMILIES,
    NoUsableReferenceError,
)

__all__ = ["FastUsable", "FastReferences", "CompiledReference", "draw_kinds",
           "state_address"]

# the keywords of the plain makers (their defaults)
_LEAD_IN = 0.5  # ellipse_reference
_ELLIPSE = (0.040, 0.040, 0.05e-3, 0.5)  # Ellipse / thesis_ellipse: ax, ay, az (m), omega
_COMPONENTS, _BAND, _RAMP = 3, (0.2, 1.5), 0.5  # random_smooth
_MOVE, _DWELL, _SEPARATION = 0.6, 0.3, 0.01  # point_to_point, biopsy_targets
_KIND = {name: i for i, name in enumerate(FAMILIES)}  # ellipse 0, random 1, point_to_point 2
# columns of a grid: t; ellipse piece, time in it, lead-in shape, rate; random ramp, rate;
# point-to-point piece, time in it, move shape, rate
_G_T, _G_EI, _G_ET, _G_ES, _G_ER, _G_RR, _G_RD, _G_PI, _G_PT, _G_PS, _G_PR = range(11)

_wrap = numba.njit(cache=True)(kinematics.wrap_angle)  # the package's one angle wrap


@numba.njit(cache=True, nogil=True)
def _usable_point(lim, kin, x, y, z, z_min, det_margin, mode_sign, A):
    # falcon_twin.workspace.usable of one point: the batch IGM of kinematics.inverse (its
    # wrapping and joint-range tests), A_r of kinematics.constraint_matrices (eqs 24-26) and
    # its determinant; lim: theta1, theta2 - theta1, theta3 ranges (lo, hi) x 3
    # kin: a, b, c, d, r, s, pv0, cos phi (3), sin phi (3); A: scratch (3, 3)
    a, b, c, d, r, s, pv0 = kin[0], kin[1], kin[2], kin[3], kin[4], kin[5], kin[6]
    if not z > z_min:
        return False
    for i in range(3):
        cp, sp = kin[7 + i], kin[10 + i]
        pu = cp * x + sp * y - r  # eq 8
        pv = -sp * x + cp * y + pv0  # eq 8
        arg3 = (pv - s) / b  # eq 9
        if not abs(arg3) <= 1.0:
            return False
        th3 = np.arccos(arg3)  # eq 9
        K = 2.0 * d + b * np.sin(th3)
        X = pu + c
        rho = np.hypot(X, z)
        arg1 = (rho**2 + a**2 - K**2) / (2.0 * a * rho)  # ERRATA E3 closed form of eq 12
        if not (abs(arg1) <= 1.0 and rho > 0):
            return False
        th1 = np.arctan2(z, X) - np.arccos(arg1)  # ERRATA E3
        th1 = -_wrap(-th1)  # to (-pi, pi], as kinematics.inverse
        th2 = np.arctan2(z - a * np.sin(th1), X - a * np.cos(th1))  # eq 13, ERRATA E2
        rel = _wrap(th2 - th1)
        if not (lim[0] <= th1 <= lim[1] and lim[2] <= rel <= lim[3]
                and lim[4] <= th3 <= lim[5]):
            return False
        s2, c2 = np.sin(th2), np.cos(th2)
        s3, c3 = np.sin(th3), np.cos(th3)
        A[i, 0] = c2 * s3 * cp - c3 * sp  # eq 24
        A[i, 1] = c2 * s3 * sp + c3 * cp  # eq 25
        A[i, 2] = s2 * s3  # eq 26
    # det A_r by cofactors (the reference: np.linalg.det, LU; equal to rounding)
    det = (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
           - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
           + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
    return np.sign(det) == mode_sign and abs(det) >= det_margin


@numba.njit(cache=True, nogil=True)
def _usable(lim, kin, xyz, z_min, det_margin, mode_sign, out):
    # _usable_point of every row of xyz (m, 3) into out (m,)
    A = np.empty((3, 3))
    for m in range(xyz.shape[0]):
        out[m] = _usable_point(lim, kin, xyz[m, 0], xyz[m, 1], xyz[m, 2], z_min, det_margin,
                               mode_sign, A)
    return out


def _kin(p) -> np.ndarray:
    return np.array([p.a, p.b, p.c, p.d, p.r, p.s, p.pv0,
                     *[math.cos(v) for v in p.phi], *[math.sin(v) for v in p.phi]])


class FastUsable:
    """:func:`falcon_twin.workspace.usable` of one robot, compiled (the same operations point
    by point; a decision can differ only for a point within rounding of a boundary).
    ``usable(params, xyz, *, z_min, det_margin, mode_sign)`` as the original; ``params`` must
    be the robot it was made for."""

    def __init__(self, params) -> None:
        self.params = params
        self.kin = _kin(params)
        self.lim = np.array([*params.theta1_range, *params.theta2_rel_range,
                             *params.theta3_range], dtype=float)

    def __call__(self, params, xyz, *, z_min: float = 0.0,
                 det_margin: float = workspace.DET_MARGIN, mode_sign: float | None = None):
        if params is not self.params and params != self.params:
            raise ValueError("FastUsable called with another robot's parameters")
        xyz = np.asarray(xyz, dtype=float)
        pts = np.ascontiguousarray(xyz.reshape(-1, 3))
        sign = workspace.working_mode_sign(params) if mode_sign is None else float(mode_sign)
        out = np.empty(len(pts), dtype=np.bool_)
        _usable(self.lim, self.kin, pts, float(z_min), float(det_margin), sign, out)
        return out.reshape(xyz.shape[:-1])


def _p2p_pieces(duration: float) -> int:
    """Targets of a point-to-point reference of ``duration`` s (point_to_point's count)."""
    return max(1, int(math.ceil(duration / (_MOVE + _DWELL))))


def make_grid(t, duration: float) -> np.ndarray:
    """What the families' values at times ``t`` ``(m,)`` s need and that no draw changes,
    ``(m, 11)`` (columns ``_G_*``), computed with the plain classes (the same operations on
    the same times as their ``_eval``)."""
    t = np.asarray(t, dtype=float).reshape(-1)
    g = np.zeros((len(t), 11))
    g[:, _G_T] = t
    zero, one = np.zeros(3), np.ones(3)
    for col, seq, move in ((_G_EI, (0.0, _LEAD_IN), _LEAD_IN),
                           (_G_PI, None, _MOVE)):
        if seq is None:  # point_to_point's Sequence of moves and holds
            n = _p2p_pieces(duration)
            starts = Sequence(tuple([MinimumJerk(zero, zero, _MOVE), Dwell(zero, _DWELL)] * n)
                              + (Dwell(zero),))._starts
        else:  # with_lead_in's Sequence: the lead-in, then the ellipse
            starts = np.asarray(seq)
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
        tau = t - starts[idx]  # as Sequence._eval
        shape, rate = MinimumJerk(zero, one, move)._eval(tau)  # 0 + 1 * shape
        g[:, col], g[:, col + 1] = idx, tau
        g[:, col + 2], g[:, col + 3] = shape[:, 0], rate[:, 0]
    g[:, _G_RR], g[:, _G_RD] = plain._ramp(t, _RAMP)
    return g


@numba.njit(cache=True, nogil=True)
def _evaluate(kind, spec, g, out_x, out_v):
    # the reference `spec` of family `kind` at the rows of grid g: out_x, out_v (m, 3)
    for j in range(g.shape[0]):
        if kind == 0:  # Sequence(MinimumJerk(start, x0, lead_in), Ellipse) (thesis 6.2)
            if g[j, 1] == 0.0:
                for i in range(3):
                    d = spec[3 + i] - spec[i]
                    out_x[j, i] = spec[i] + d * g[j, 3]
                    out_v[j, i] = d * g[j, 4]
            else:
                ax, ay, az, om, ph = spec[9], spec[10], spec[11], spec[12], spec[13]
                a = om * g[j, 2] + ph
                c, s = math.cos(a), math.sin(a)
                out_x[j, 0] = spec[6] + ax * c  # 6.2: 40 cos(0.5 t)
                out_x[j, 1] = spec[7] + ay * s  # 6.2: 40 sin(0.5 t)
                out_x[j, 2] = spec[8] + az * s  # 6.2: 0.05 sin(0.5 t)
                out_v[j, 0] = om * (-ax * s)
                out_v[j, 1] = om * (ay * c)
                out_v[j, 2] = om * (az * c)
        elif kind == 1:  # RandomSmooth: center, amplitudes, omegas, phases (3, 3) each
            t, r, rd = g[j, 0], g[j, 5], g[j, 6]
            for i in range(3):
                f = 0.0
                fd = 0.0
                for k in range(3):
                    amp, w, ph = spec[3 + 3 * k + i], spec[12 + 3 * k + i], spec[21 + 3 * k + i]
                    arg = w * t + ph
                    term = amp * (math.sin(arg) - math.sin(ph))
                    dterm = (amp * w) * math.cos(arg)
                    if k == 0:
                        f, fd = term, dterm
                    else:
                        f, fd = f + term, fd + dterm
                out_x[j, i] = spec[i] + r * f
                out_v[j, i] = rd * f + r * fd
        else:  # Sequence of MinimumJerk(P[m-1], P[m]), Dwell(P[m]) ..., Dwell(P[n-1])
            n = int(spec[0])
            piece = int(g[j, 7])
            m = min(piece // 2, n - 1)
            end = 4 + 3 * m
            if piece % 2 == 0 and piece < 2 * n:
                begin = 1 if m == 0 else 4 + 3 * (m - 1)
                for i in range(3):
                    d = spec[end + i] - spec[begin + i]
                    out_x[j, i] = spec[begin + i] + d * g[j, 9]
                    out_v[j, i] = d * g[j, 10]
            else:
                for i in range(3):
                    out_x[j, i] = spec[end + i]
                    out_v[j, i] = 0.0


@numba.njit(cache=True, nogil=True)
def _check(kind, spec, g, lim, kin, det_margin, mode_sign, xs, vs):
    # every row of grid g usable (make_reference's check; False at the first that is not);
    # xs, vs: scratch (m, 3)
    _evaluate(kind, spec, g, xs, vs)
    A = np.empty((3, 3))
    for j in range(xs.shape[0]):
        if not _usable_point(lim, kin, xs[j, 0], xs[j, 1], xs[j, 2], 0.0, det_margin,
                             mode_sign, A):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _select(cand, lim, kin, det_margin, mode_sign, min_separation, targets, count):
    # biopsy_targets' loop over one batch of candidates: the usable ones at least
    # min_separation from the previous target, appended to targets[count:]; the new count.
    # A candidate's usable check runs only when it is needed (after its distance, before the
    # batch is full): the same targets as checking the whole batch first
    A = np.empty((3, 3))
    n = targets.shape[0]
    for m in range(cand.shape[0]):
        lx, ly, lz = targets[count - 1, 0], targets[count - 1, 1], targets[count - 1, 2]
        dx, dy, dz = cand[m, 0] - lx, cand[m, 1] - ly, cand[m, 2] - lz
        if (math.sqrt(dx * dx + dy * dy + dz * dz) >= min_separation
                and _usable_point(lim, kin, cand[m, 0], cand[m, 1], cand[m, 2], 0.0,
                                  det_margin, mode_sign, A)):
            for i in range(3):
                targets[count, i] = cand[m, i]
            count += 1
            if count == n:
                break
    return count


# The generator calls of the draws, compiled: NumPy's own C functions of the PCG64 bit
# generator (the default of numpy.random.default_rng and gymnasium's seeding), called
# through ctypes on a Generator's state, with the arithmetic of NumPy's distributions
# (random_uniform, buffered_bounded_lemire_uint32). The state is the Generator's own, so a
# compiled draw and a NumPy draw may follow each other on one generator.
# tests/test_envs_vec.py compares draws and the generator's state after them with NumPy's.
_PCG64 = np.random.PCG64(0).ctypes
_next_double = _PCG64.next_double
_next_uint32 = _PCG64.next_uint32
_next_uint64 = _PCG64.next_uint64
# NumPy's ziggurat tables of the standard normal (ziggurat_constants.h), as numba holds them
_WI, _KI, _FI = _zig.wi_double, _zig.ki_double, _zig.fi_double
_NOR_R, _NOR_INV_R = _zig.ziggurat_nor_r, _zig.ziggurat_nor_inv_r


def state_address(rng: np.random.Generator) -> int:
    """The address of ``rng``'s bit generator state for the compiled draws, or 0 when its bit
    generator is not PCG64 (then only NumPy draws from it)."""
    bg = rng.bit_generator
    return int(bg.ctypes.state_address) if type(bg) is np.random.PCG64 else 0


@numba.njit(cache=False, nogil=True)  # calls C through ctypes pointers
def _uniform(state, low, high):
    # Generator.uniform(low, high): random_uniform, low + (high - low) next_double
    return low + (high - low) * _next_double(state)


@numba.njit(cache=False, nogil=True)
def _integers(state, high):
    # Generator.integers(high) (int64, 0 <= v < high < 2**32): random_bounded_uint64_fill's
    # 32-bit path, Lemire's multiply-shift with rejection (buffered_bounded_lemire_uint32)
    rng = np.uint64(high - 1)
    excl = rng + np.uint64(1)
    m = np.uint64(_next_uint32(state)) * excl
    leftover = m & np.uint64(0xFFFFFFFF)
    if leftover < excl:
        threshold = (np.uint64(0xFFFFFFFF) - rng) % excl
        while leftover < threshold:
            m = np.uint64(_next_uint32(state)) * excl
            leftover = m & np.uint64(0xFFFFFFFF)
    return np.int64(m >> np.uint64(32))


@numba.njit(cache=False, nogil=True)
def _draw_spec(state, kind, start, home, spec):
    # FastReferences.spec of an ellipse (kind 0) or a random (kind 1) reference from the
    # generator at `state`, into spec[:14] or spec[:30] (the same calls and arithmetic)
    if kind == 0:  # ellipse_reference
        ax, ay, az, om = _ELLIPSE
        phase = _uniform(state, 0.0, 2 * math.pi)
        a = om * 0.0 + phase  # Ellipse at t = 0: the end of the lead-in
        for i in range(3):
            spec[i] = start[i]
            spec[6 + i] = home[i]
        spec[3] = home[0] + ax * math.cos(a)
        spec[4] = home[1] + ay * math.sin(a)
        spec[5] = home[2] + az * math.sin(a)
        spec[9], spec[10], spec[11], spec[12], spec[13] = ax, ay, az, om, phase
        return
    # random_smooth: w, ph, a (3, 3) each, drawn in that order, C order
    lo, hi = _BAND
    for j in range(9):
        spec[12 + j] = 2 * math.pi * _uniform(state, lo, hi)
    for j in range(9):
        spec[21 + j] = _uniform(state, 0.0, 2 * math.pi)
    for j in range(9):
        spec[3 + j] = _uniform(state, 0.2, 1.0)
    for i in range(3):  # a *= 0.5 radius / a.sum(axis=0)
        f = 0.5 * DEFAULT_RADIUS / ((spec[3 + i] + spec[6 + i]) + spec[9 + i])
        for k in range(3):
            spec[3 + 3 * k + i] *= f
        spec[i] = start[i]


@numba.njit(cache=False, nogil=True)
def draw_kinds(states, resetting, kinds, start, home, specs):
    """The first draw of each robot of ``resetting`` (bool ``(n,)``) from its generator's
    state (``states`` ``(n,)``, :func:`state_address`): the family when ``kinds[r]`` is -1
    (``"mixed"``: ``integers(3)`` into ``kinds[r]``), then an ellipse or random reference's
    spec into ``specs[r]``; a point-to-point robot (kind 2) keeps its spec for NumPy
    (:meth:`FastReferences.spec`). The calls of ``episode_family`` and ``spec``."""
    for r in range(resetting.shape[0]):
        if resetting[r]:
            if kinds[r] < 0:
                kinds[r] = _integers(states[r], len(FAMILIES))
            if kinds[r] < 2:
                _draw_spec(states[r], kinds[r], start, home, specs[r])


@numba.njit(cache=False, nogil=True)
def _standard_normal(state):
    # Generator.standard_normal: NumPy's ziggurat (random_standard_normal) on its tables
    while True:
        r = _next_uint64(state)
        idx = r & np.uint64(0xFF)
        r >>= np.uint64(8)
        sign = r & np.uint64(1)
        rabs = (r >> np.uint64(1)) & np.uint64(0x000FFFFFFFFFFFFF)
        x = rabs * _WI[idx]
        if sign & np.uint64(1):
            x = -x
        if rabs < _KI[idx]:
            return x
        if idx == 0:
            while True:
                xx = -_NOR_INV_R * math.log1p(-_next_double(state))
                yy = -math.log1p(-_next_double(state))
                if yy + yy > xx * xx:
                    if (rabs >> np.uint64(8)) & np.uint64(1):
                        return -(_NOR_R + xx)
                    return _NOR_R + xx
        elif ((_FI[idx - 1] - _FI[idx]) * _next_double(state) + _FI[idx]
              < math.exp(-0.5 * x * x)):
            return x


@numba.njit(cache=False, nogil=True)
def _ball_draws(state, d, u):
    # biopsy_targets' draws of one batch of candidates: d (64, 3) normal(size=(64, 3)), then
    # u (64, 1) uniform(size=(64, 1)), C order
    for m in range(d.shape[0]):
        for i in range(3):
            d[m, i] = 0.0 + 1.0 * _standard_normal(state)  # random_normal(0, 1)
    for m in range(u.shape[0]):
        u[m, 0] = _uniform(state, 0.0, 1.0)


@numba.njit(cache=True, nogil=True)
def _ball_candidates(d, root, radius, start, cand):
    # biopsy_targets' candidates start + d radius u^(1/3) / |d| (root: u^(1/3) by NumPy,
    # whose SIMD power rounds unlike the C library's); |d| as np.linalg.norm(d, axis=1)
    for m in range(d.shape[0]):
        norm = math.sqrt(d[m, 0] * d[m, 0] + d[m, 1] * d[m, 1] + d[m, 2] * d[m, 2])
        f = (radius * root[m, 0]) / norm
        for i in range(3):
            cand[m, i] = start[i] + d[m, i] * f


class CompiledReference(Trajectory):
    """A reference drawn by :class:`FastReferences`: ``family``, its numbers ``spec`` (the
    layout of ``_evaluate``) and ``duration`` as the plain ``Trajectory`` of the same draw."""

    def __init__(self, family: str, spec: np.ndarray, duration: float, horizon: float) -> None:
        self.family, self.kind, self.spec = family, _KIND[family], spec
        self.duration = duration
        self._horizon = horizon  # the episode's duration (point_to_point's piece count)

    def _eval(self, t):
        return self.fill(make_grid(t, self._horizon))

    def fill(self, grid, out_x=None, out_v=None):
        """Values at the rows of a grid (:func:`make_grid`) into ``out_x``, ``out_v``
        ``(m, 3)`` (new arrays when None); returns them."""
        m = grid.shape[0]
        out_x = np.empty((m, 3)) if out_x is None else out_x
        out_v = np.empty((m, 3)) if out_v is None else out_v
        _evaluate(self.kind, self.spec, grid, out_x, out_v)
        return out_x, out_v


class FastReferences:
    """:func:`~falcon_twin.envs.references.make_reference` with its default keywords for one
    robot ``params``, episode ``duration`` s and ``start`` (3,) m, compiled: :meth:`draw`
    makes the same generator calls in the same order and returns a
    :class:`CompiledReference` with the plain reference's values. ``usable`` is the robot's
    :class:`FastUsable`."""

    def __init__(self, params, duration: float, start, usable: FastUsable | None = None) -> None:
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be positive and finite, got {duration!r}")
        self.params, self.duration = params, float(duration)
        self.start = np.array(start, dtype=float)
        self.usable = FastUsable(params) if usable is None else usable
        self.home = workspace.home_position(params)
        self.sign = workspace.working_mode_sign(params)
        self.margin = float(workspace.DET_MARGIN)
        t = np.linspace(0.0, duration, max(2, int(duration * plain._CHECK_RATE) + 1))
        self.check_grid = make_grid(t, self.duration)  # make_reference's samples
        m = len(t)
        self._xs, self._vs = np.empty((m, 3)), np.empty((m, 3))
        self.n_targets = _p2p_pieces(self.duration)
        #: the longest spec of a draw (ellipse 14, random 30, point-to-point 4 + 3 targets)
        self.spec_size = max(14, 30, 4 + 3 * self.n_targets)
        ax, ay, az, om = _ELLIPSE
        self._ellipse_duration = _LEAD_IN + 2 * math.pi / om  # with_lead_in's, one turn
        # biopsy_targets' batch of 64 candidates: normal draws, uniform draws, their cube
        # roots, the candidates
        self._ball = (np.empty((64, 3)), np.empty((64, 1)), np.empty((64, 1)),
                      np.empty((64, 3)))
        #: per family (FAMILIES' order): the length of its spec and its reference's duration
        self.spec_sizes = (14, 30, 4 + 3 * self.n_targets)
        self.durations = (self._ellipse_duration, self.duration, math.inf)

    def draw(self, family: str, rng: np.random.Generator, tried: int = 0) -> CompiledReference:
        """A reference of ``family`` (one of :data:`~falcon_twin.envs.references.FAMILIES`)
        drawn from ``rng``, redrawn until usable (as ``make_reference``); ``tried``: draws of
        this reference already taken from ``rng`` (:meth:`spec`) and found unusable."""
        if family not in _KIND:
            raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
        kind = _KIND[family]
        u = self.usable
        for _ in range(plain._MAX_DRAWS - tried):
            spec, duration = self.spec(family, rng)
            if _check(kind, spec, self.check_grid, u.lim, u.kin, self.margin, self.sign,
                      self._xs, self._vs):
                return self.reference(family, spec, duration)
        raise NoUsableReferenceError(
            f"no {family!r} reference of {self.duration} s stayed in the usable workspace of "
            f"{self.params.name!r} in {plain._MAX_DRAWS} draws"
        )

    def reference(self, family: str, spec, duration: float) -> CompiledReference:
        """The reference of a draw (:meth:`spec`) that passed the usable check."""
        return CompiledReference(family, spec, duration, self.duration)

    def spec(self, family: str, rng: np.random.Generator,
             state: int | None = None) -> tuple[np.ndarray, float]:
        """One draw of ``family`` from ``rng`` before its usable check: the numbers of
        ``_evaluate`` (:attr:`CompiledReference.spec`) and the reference's duration s.
        :meth:`draw` checks it (``_check`` on :attr:`check_grid`) and redraws. ``state``:
        :func:`state_address` of ``rng`` when the caller has it (a point-to-point draw's
        normal and uniform draws are compiled on a PCG64 state, else NumPy's)."""
        start = self.start
        if family == "ellipse":  # ellipse_reference
            ax, ay, az, om = _ELLIPSE
            phase = float(rng.uniform(0.0, 2 * math.pi))
            c = self.home
            a = om * 0.0 + phase  # Ellipse at t = 0: the end of the lead-in
            x0 = (c[0] + ax * math.cos(a), c[1] + ay * math.sin(a), c[2] + az * math.sin(a))
            return np.array([*start, *x0, *c, ax, ay, az, om, phase]), self._ellipse_duration
        if family == "random":  # random_smooth
            k = _COMPONENTS
            w = 2 * math.pi * rng.uniform(_BAND[0], _BAND[1], size=(k, 3))
            ph = rng.uniform(0.0, 2 * math.pi, size=(k, 3))
            a = rng.uniform(0.2, 1.0, size=(k, 3))
            a *= 0.5 * DEFAULT_RADIUS / a.sum(axis=0, keepdims=True)
            return np.concatenate([start, a.ravel(), w.ravel(), ph.ravel()]), self.duration
        # point_to_point: biopsy_targets about start, then the moves
        n = self.n_targets
        targets = np.empty((n + 1, 3))
        targets[0] = start  # the previous target of the first
        count = 1
        u = self.usable
        d, uni, root, cand = self._ball
        state = state_address(rng) if state is None else state
        for _ in range(200):
            if state:
                _ball_draws(state, d, uni)
            else:
                d[:] = rng.normal(size=(64, 3))
                uni[:] = rng.uniform(size=(64, 1))
            np.power(uni, 1 / 3, out=root)
            _ball_candidates(d, root, DEFAULT_RADIUS, start, cand)
            count = _select(cand, u.lim, u.kin, self.margin, self.sign, _SEPARATION, targets,
                            count)
            if count == n + 1:
                return np.concatenate([[n], start, targets[1:].ravel()]), math.inf
        raise NoUsableReferenceError(
            f"found only {count - 1} of {n} usable biopsy targets within "
            f"{DEFAULT_RADIUS * 1e3:.0f} mm of home for parameters {self.params.name!r}: use a "
            "smaller radius"
        )

"""The compiled fast path of :meth:`falcon_twin.plant.core.Plant.step` (numba).

One call runs a whole control period: MuJoCo's C ``mj_step`` (called through ctypes from the
compiled code, on the live ``MjData``), the loop projection when a step left the loops open
(:func:`close_loops`), the encoder update after every physics step, then
``mj_kinematics`` and the ground truth of :class:`~falcon_twin.plant.core.Sample`, packed into
one float array. It repeats, operation for operation, the plain Python path of
:class:`~falcon_twin.plant.core.Plant` (``fast=False``), which stays the readable reference;
``tests/test_plant.py`` checks the two against each other.

Layout of the arrays (built once by :class:`~falcon_twin.plant.core.Plant`):

- ``index`` int64: motor qpos addresses (3), motor dof addresses (3), platform qpos address,
  number of loops ``L``, then the ``L`` loop site pairs (rod end, platform ball), then the
  number ``H`` of limited hinges and their ``H`` qpos addresses.
- ``config`` float64: home theta1 (3), cable ratio, encoder pitch (rad of motor shaft),
  single-channel phase (fraction of a pitch), single-channel rest time (s), supply voltage,
  k_t, R_m, i_max, split (1.0: step as ``mj_step2`` then ``mj_step1``, see
  :class:`~falcon_twin.plant.core.Plant`; 0.0: ``mj_step``, then ``mj_kinematics``), then
  the loop gates of :func:`close_loops` (from offset 12): the gate (m; ``inf``: never), the
  stop gate (m), and per limited hinge of ``index`` its range and limit margin (rad).
- ``out`` float64 (``OUT_SIZE``): see the ``OUT_*`` offsets.

Loop projection (:func:`close_loops`, issue 15 part 3; the research is
``experiments/loop_settings.py``, variant ``c_project_gated8_M``): at the 1 ms step the
implicit integrator leaves the loops open by up to 6e-5 m at stop impacts (its O(dt^2) error
on the curved loops; the equality solref is already deadbeat). After a step whose largest loop
misfit exceeds the gate (:data:`LOOP_GATE`, 8e-6 m; :data:`LOOP_STOP_GATE`, 5e-6 m, in a step
that leaves a joint at or past its stop: resting on its knee stop the optimized robot turns
a misfit under 8e-6 m into 1.01e-4 m of platform error), one Gauss-Newton step projects the
positions back onto the closed-loop geometry and the velocities onto its tangent space, both
minimum-norm in the kinetic-energy metric (the heavy motor joints move least), then
``mj_step1`` recomputes the positions and velocities of the projected state. This is
post-stabilisation of the constraint manifold, stepping code and not a MuJoCo option: a plain
``mujoco.mj_step`` or ``mujoco.rollout`` of the same model does not do it. Smooth runs whose
misfit stays under the gate never trigger it (their states are bit for bit unchanged).
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import mujoco
import numba
import numpy as np

__all__ = ["period", "close_loops", "load_callbacks", "loop_misfit", "entry_point", "LOOP_GATE",
           "LOOP_STOP_GATE", "OUT_SIZE", "OUT_BAD", "OUT_PROJECTED", "QUADRATURE", "SINGLE"]

QUADRATURE, SINGLE = 0, 1
OUT_TIME = 0
OUT_THETA1 = 1
OUT_THETA1_DOT = 4
OUT_XYZ = 7
OUT_MISFIT = 10
OUT_ROTATION = 11
OUT_CURRENT = 12
OUT_BAD = 15  # bad-state warnings raised during the period (MuJoCo reset the state)
OUT_PROJECTED = 16  # physics steps of the period after which close_loops projected the loops
OUT_SIZE = 17
#: m, the largest loop misfit a physics step may leave before :func:`close_loops` projects
#: (issue 15's goal is < 1e-5 m; 8e-6 m fires on 0.1-1.5 % of the steps of slamming random
#: PWM: ``experiments/loop_settings.py``, variant ``c_project_gated8_M``)
LOOP_GATE = 8e-6
#: m, the gate instead of :data:`LOOP_GATE` after a step that leaves a limited joint at or past
#: its stop (a joint-limit row of MuJoCo's constraint set): on its knee stop the optimized
#: robot turns a misfit under 8e-6 m into 1.01e-4 m of platform error against
#: ``kinematics.forward`` (issue 15's goal: <= 1e-4 m); with 5e-6 m its drops end within
#: 4.0e-5 m. Runs that never reach a stop never meet it (docs/model.md)
LOOP_STOP_GATE = 5e-6
#: relative Tikhonov term of the loops' Gram matrix (18 rows of rank 15: regularised)
_GRAM_EPS = 1e-12
#: mjtWarning entries that mean MuJoCo found a bad state and reset it
BAD_WARNINGS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                int(mujoco.mjtWarning.mjWARN_BADQACC))
_W0, _W1, _W2 = BAD_WARNINGS


def _libmujoco() -> ctypes.CDLL:
    folder = Path(mujoco.__file__).parent
    found = sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib"))
    if not found:
        raise ImportError(f"no libmujoco shared library next to {mujoco.__file__}")
    return ctypes.CDLL(str(found[0]))


_lib = _libmujoco()
_mj_step = _lib.mj_step
_mj_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
_mj_step.restype = None
_mj_kinematics = _lib.mj_kinematics
_mj_kinematics.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
_mj_kinematics.restype = None
_mj_step1 = _lib.mj_step1
_mj_step1.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
_mj_step1.restype = None
_mj_step2 = _lib.mj_step2
_mj_step2.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
_mj_step2.restype = None
_mj_jacSite = _lib.mj_jacSite
_mj_jacSite.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                        ctypes.c_int]
_mj_jacSite.restype = None
_mj_solveM = _lib.mj_solveM
_mj_solveM.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                       ctypes.c_int]
_mj_solveM.restype = None
_mj_integratePos = _lib.mj_integratePos
_mj_integratePos.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                             ctypes.c_double]
_mj_integratePos.restype = None


def entry_point(dispatcher, *args):
    """Calls the numba ``dispatcher`` with ``args`` (compiling it if needed) and returns its
    compiled entry point for exactly these argument types: calling that skips the
    dispatcher's type checks (about 0.4 us a call of 20 arguments). Only for callers whose
    argument types are fixed by construction: the entry point does not check layouts (a
    non-contiguous array would be read as contiguous). Falls back to the dispatcher."""
    dispatcher(*args)
    overload = dispatcher.overloads.get(tuple(numba.typeof(a) for a in args))
    return dispatcher if overload is None else overload.entry_point


@numba.njit(cache=True)
def loop_misfit(site_xpos, index):
    """The largest distance (m) between the two balls of any loop: the site pairs of
    ``index`` (module docstring) in ``site_xpos`` (nsite, 3)."""
    worst = 0.0
    for r in range(index[7]):
        s1 = index[8 + 2 * r]
        s2 = index[9 + 2 * r]
        g0 = site_xpos[s1, 0] - site_xpos[s2, 0]
        g1 = site_xpos[s1, 1] - site_xpos[s2, 1]
        g2 = site_xpos[s1, 2] - site_xpos[s2, 2]
        worst = max(worst, g0 * g0 + g1 * g1 + g2 * g2)
    return math.sqrt(worst)


@numba.njit(cache=True)
def at_a_stop(qpos, index, limits, at):
    """True if a limited hinge of ``index`` (after the loop pairs: ``H``, then ``H`` qpos
    addresses) is at or past its stop: MuJoCo's condition for a joint-limit row
    (``mj_instantiateLimit``: ``q - lo < margin`` or ``hi - q < margin``), with
    ``(lo, hi, margin)`` of hinge ``h`` at ``limits[at + 3 h]`` (rad)."""
    h0 = 8 + 2 * index[7]
    for h in range(index[h0]):
        q = qpos[index[h0 + 1 + h]]
        k = at + 3 * h
        if q - limits[k] < limits[k + 2] or limits[k + 1] - q < limits[k + 2]:
            return True
    return False


@numba.njit(cache=True)
def _loop_rows(site_xpos, index, jac, qvel, J, rhs):
    """The loops' residual and Jacobian: ``J[3k + a] = jac[2k, a] - jac[2k + 1, a]`` of the
    site Jacobians ``jac (2 L, 3, nv)`` (rod end, platform ball of each pair of ``index``),
    ``rhs[:, 0] = r`` (the residual ``x_rod_end - x_platform_ball``) and ``rhs[:, 1] = J v``."""
    nv = qvel.shape[0]
    for k in range(index[7]):
        s1 = index[8 + 2 * k]
        s2 = index[9 + 2 * k]
        for a in range(3):
            rhs[3 * k + a, 0] = site_xpos[s1, a] - site_xpos[s2, a]
            for b in range(nv):
                J[3 * k + a, b] = jac[2 * k, a, b] - jac[2 * k + 1, a, b]
    rhs[:, 1] = J @ qvel


@numba.njit(cache=True)
def _loop_correction(X, J, rhs, dq, dv):
    """The minimum-norm corrections ``(dq, dv) = -X^T G^-1 (r, J v)`` of :func:`close_loops`
    into ``dq``, ``dv`` from ``X = J M^-1``, ``J`` and ``rhs = (r, J v)``: ``G = J X^T``
    plus the relative Tikhonov term (:data:`_GRAM_EPS`), solved by Cholesky."""
    n = J.shape[0]
    G = J @ X.T
    trace = 0.0
    for i in range(n):
        trace += G[i, i]
    for i in range(n):
        G[i, i] += _GRAM_EPS * trace / n
    L = np.linalg.cholesky(G)
    y = np.linalg.solve(L, rhs)  # L y = rhs
    x = np.linalg.solve(L.T, y)  # L^T x = y
    dq[:] = -(X.T @ x[:, 0])
    dv[:] = -(X.T @ x[:, 1])


# The projection's array work as C callbacks compiled once and cached on disk: close_loops and
# period (cache=False: they call MuJoCo through ctypes pointers) call them through their
# addresses as they call MuJoCo. A plain njit call would link the callees' code into theirs
# and optimise it again in every process (seconds of LLVM for the linear algebra). Made by
# load_callbacks (the first Plant), not at import: numba bakes them into close_loops and
# period when these compile, so they must exist by then.
_f8p = numba.types.CPointer(numba.types.float64)
_i8p = numba.types.CPointer(numba.types.int64)
_i8 = numba.types.int64
_ROWS_SIG = numba.types.void(_f8p, _i8p, _f8p, _f8p, _f8p, _f8p, _i8, _i8, _i8)
_CORRECTION_SIG = numba.types.void(_f8p, _f8p, _f8p, _f8p, _f8p, _i8, _i8)


def _loop_rows_c(site_xpos, index, jac, qvel, J, rhs, nsite, nl, nv):
    """:func:`_loop_rows` on raw pointers (shapes: ``nsite``, ``nl`` loops, ``nv``)."""
    _loop_rows(numba.carray(site_xpos, (nsite, 3)), numba.carray(index, (8 + 2 * nl,)),
               numba.carray(jac, (2 * nl, 3, nv)), numba.carray(qvel, (nv,)),
               numba.carray(J, (3 * nl, nv)), numba.carray(rhs, (3 * nl, 2)))


def _loop_correction_c(X, J, rhs, dq, dv, n, nv):
    """:func:`_loop_correction` on raw pointers (``n`` loop rows, ``nv``)."""
    _loop_correction(numba.carray(X, (n, nv)), numba.carray(J, (n, nv)),
                     numba.carray(rhs, (n, 2)), numba.carray(dq, (nv,)),
                     numba.carray(dv, (nv,)))


_callbacks: list = []  # the compiled CFunc objects (they own the code the pointers reach)
_loop_rows_ptr = _loop_correction_ptr = None


def load_callbacks() -> None:
    """Compile (first time on a machine) or load from numba's disk cache the projection's C
    callbacks, and bind their pointers for :func:`close_loops` and :func:`period`; call it
    before either compiles (:class:`~falcon_twin.plant.core.Plant` does). Idempotent."""
    global _loop_rows_ptr, _loop_correction_ptr
    if _callbacks:
        return
    rows = numba.cfunc(_ROWS_SIG, cache=True)(_loop_rows_c)
    correction = numba.cfunc(_CORRECTION_SIG, cache=True)(_loop_correction_c)
    vp, ci = ctypes.c_void_p, ctypes.c_int64
    _loop_rows_ptr = ctypes.CFUNCTYPE(None, vp, vp, vp, vp, vp, vp, ci, ci, ci)(rows.address)
    _loop_correction_ptr = ctypes.CFUNCTYPE(None, vp, vp, vp, vp, vp, ci, ci)(
        correction.address)
    _callbacks.extend([rows, correction])


@numba.njit(cache=False)  # calls C through ctypes pointers: cannot be cached on disk
def close_loops(model_ptr, data_ptr, qpos, qvel, site_xpos, index, gates, at):
    """Project the loops closed when their largest misfit exceeds the gate ``gates[at]`` (m),
    or the stop gate ``gates[at + 1]`` while a limited hinge of ``index`` is at or past its
    stop (:func:`at_a_stop`, the ranges from ``gates[at + 2]``: the layout of ``config``
    from offset 12 in the module docstring); returns 1 if it projected, else 0. Needs the
    position and velocity stages of the current state (``mj_step1`` done: site positions,
    Jacobians and the factorised mass matrix current).

    With the loop residual ``r = x_rod_end - x_platform_ball`` (3 L,) of the ``L`` site pairs
    of ``index``, its Jacobian ``J`` (3 L, nv) (``mj_jacSite``) and ``X = J M^-1``
    (``mj_solveM``), the minimum-norm corrections in the kinetic-energy metric
    ``dq = -X^T G^-1 r`` and ``dv = -X^T G^-1 J v`` with ``G = J X^T + eps tr(G)/3L I``
    (Cholesky; 18 rows of rank 15, regularised): ``qpos <- qpos (+) dq``
    (``mj_integratePos``), ``qvel += dv``, then ``mj_step1`` for the projected state. One
    Gauss-Newton step: the residual left is second order in ``r`` (4-6e-9 m from 6e-5 m).
    Only the MuJoCo calls are here; the array work is :func:`_loop_rows` and
    :func:`_loop_correction`, called as disk-cached C callbacks (``_loop_rows_c``,
    ``_loop_correction_c``, :func:`load_callbacks`) so that no process compiles the linear
    algebra again."""
    misfit = loop_misfit(site_xpos, index)
    if not misfit > gates[at]:
        if not (misfit > gates[at + 1] and at_a_stop(qpos, index, gates, at + 2)):
            return 0
    nl = index[7]
    n = 3 * nl
    nv = qvel.shape[0]
    # one work buffer (one allocation to compile): jac (2 L, 3, nv), J (n, nv), X (n, nv),
    # rhs (n, 2), dq (nv), dv (nv); byte addresses of each part
    work = np.empty(6 * nl * nv + 2 * n * nv + 2 * n + 2 * nv)
    jac = work.ctypes.data
    J = jac + 8 * (6 * nl * nv)
    X = J + 8 * (n * nv)
    rhs = X + 8 * (n * nv)
    dq = rhs + 8 * (2 * n)
    off_dv = 6 * nl * nv + 2 * n * nv + 2 * n + nv
    for k in range(2 * nl):
        _mj_jacSite(model_ptr, data_ptr, jac + 8 * (3 * nv * k), 0, index[8 + k])
    _loop_rows_ptr(site_xpos.ctypes.data, index.ctypes.data, jac, qvel.ctypes.data, J, rhs,
                   site_xpos.shape[0], nl, nv)
    _mj_solveM(model_ptr, data_ptr, X, J, n)  # rows of J M^-1
    _loop_correction_ptr(X, J, rhs, dq, dq + 8 * nv, n, nv)
    _mj_integratePos(model_ptr, qpos.ctypes.data, dq, 1.0)
    for b in range(nv):
        qvel[b] += work[off_dv + b]
    _mj_step1(model_ptr, data_ptr)
    return 1


@numba.njit(cache=False)  # calls C through ctypes pointers: cannot be cached on disk
def period(nstep, time, duty, sign, out, model_ptr, data_ptr, timestep, kind, index, config,
           ctrl, qpos, qvel, site_xpos, warnings, counts, angle, direction, last_edge):
    """``nstep`` physics steps with ``ctrl = duty``, the encoder fed after each (a single
    channel counts with ``sign``, the commanded direction, +-1 or 0); then the
    positions and the ground truth into ``out``. ``time`` is ``data.time`` at the start.
    ``counts``, ``angle``, ``direction`` and ``last_edge`` are the encoder's own arrays,
    updated in place (``direction``/``last_edge`` unused by the quadrature kind)."""
    bad0 = warnings[_W0] + warnings[_W1] + warnings[_W2]
    ratio = config[3]
    pitch = config[4]
    phase = config[5]
    rest_time = config[6]
    split = config[11] > 0.5
    projected = 0
    for i in range(3):
        ctrl[i] = duty[i]
    t = time
    for _ in range(nstep):
        if split:  # mj_step's work in dm_control's order: positions current at the end
            _mj_step2(model_ptr, data_ptr)
            _mj_step1(model_ptr, data_ptr)
            projected += close_loops(model_ptr, data_ptr, qpos, qvel, site_xpos, index, config,
                                     12)
        else:
            _mj_step(model_ptr, data_ptr)
        t += timestep  # what mj_step adds to data.time
        for i in range(3):
            new = ratio * (qpos[index[i]] - config[i])  # motor-shaft angle since homing
            if kind == QUADRATURE:  # falcon_twin.encoder.QuadratureEncoder.update
                counts[i] = np.int64(math.floor(new / pitch + 0.5))
            else:  # falcon_twin.encoder.SingleChannelEncoder.update
                s = sign[i]
                want = 1 if s > 0 else (-1 if s < 0 else 0)
                if want != 0 and want != direction[i] and t - last_edge[i] >= rest_time:
                    direction[i] = want
                a = angle[i] * (1.0 / pitch) + phase
                b = new * (1.0 / pitch) + phase
                if b > a:
                    edges = np.int64(math.floor(b) - math.floor(a))
                else:
                    edges = np.int64(math.floor(a - 0.5) - math.floor(b - 0.5))
                counts[i] += direction[i] * edges
                if edges > 0:
                    last_edge[i] = t
            angle[i] = new
    if not split:
        _mj_kinematics(model_ptr, data_ptr)  # mj_step leaves positions of the step's start
    out[OUT_TIME] = t
    v_s, k_t, r_m, i_max = config[7], config[8], config[9], config[10]
    for i in range(3):
        out[OUT_THETA1 + i] = qpos[index[i]]
        w = qvel[index[3 + i]]
        out[OUT_THETA1_DOT + i] = w
        # falcon_twin.motor.current: V = R i + k_e omega (5.2), clipped to the driver limit
        u = min(max(duty[i], -1.0), 1.0)
        cur = (u * v_s - k_t * (ratio * w)) / r_m
        out[OUT_CURRENT + i] = min(max(cur, -i_max), i_max)
    p = index[6]
    for k in range(3):
        out[OUT_XYZ + k] = qpos[p + k]
    out[OUT_MISFIT] = loop_misfit(site_xpos, index)
    w, x, y, z = qpos[p + 3], qpos[p + 4], qpos[p + 5], qpos[p + 6]
    out[OUT_ROTATION] = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))
    out[OUT_BAD] = warnings[_W0] + warnings[_W1] + warnings[_W2] - bad0
    out[OUT_PROJECTED] = projected

"""The compiled fast path of :meth:`falcon_twin.plant.core.Plant.step` (numba).

One call runs a whole control period: MuJoCo's C ``mj_step`` (called through ctypes from the
compiled code, on the live ``MjData``), the encoder update after every physics step, then
``mj_kinematics`` and the ground truth of :class:`~falcon_twin.plant.core.Sample`, packed into
one float array. It repeats, operation for operation, the plain Python path of
:class:`~falcon_twin.plant.core.Plant` (``fast=False``), which stays the readable reference;
``tests/test_plant.py`` checks the two against each other.

Layout of the arrays (built once by :class:`~falcon_twin.plant.core.Plant`):

- ``index`` int64: motor qpos addresses (3), motor dof addresses (3), platform qpos address,
  number of loops ``L``, then the ``L`` loop site pairs (rod end, platform ball).
- ``config`` float64: home theta1 (3), cable ratio, encoder pitch (rad of motor shaft),
  single-channel phase (fraction of a pitch), single-channel rest time (s), supply voltage,
  k_t, R_m, i_max, split (1.0: step as ``mj_step2`` then ``mj_step1``, see
  :class:`~falcon_twin.plant.core.Plant`; 0.0: ``mj_step``, then ``mj_kinematics``).
- ``out`` float64 (``OUT_SIZE``): see the ``OUT_*`` offsets.
"""

from __future__ import annotations

import ctypes
import math
from pathlib import Path

import mujoco
import numba
import numpy as np

__all__ = ["period", "entry_point", "OUT_SIZE", "OUT_BAD", "QUADRATURE", "SINGLE"]

QUADRATURE, SINGLE = 0, 1
OUT_TIME = 0
OUT_THETA1 = 1
OUT_THETA1_DOT = 4
OUT_XYZ = 7
OUT_MISFIT = 10
OUT_ROTATION = 11
OUT_CURRENT = 12
OUT_BAD = 15  # bad-state warnings raised during the period (MuJoCo reset the state)
OUT_SIZE = 16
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


def entry_point(dispatcher, *args):
    """Calls the numba ``dispatcher`` with ``args`` (compiling it if needed) and returns its
    compiled entry point for exactly these argument types: calling that skips the
    dispatcher's type checks (about 0.4 us a call of 20 arguments). Only for callers whose
    argument types are fixed by construction: the entry point does not check layouts (a
    non-contiguous array would be read as contiguous). Falls back to the dispatcher."""
    dispatcher(*args)
    overload = dispatcher.overloads.get(tuple(numba.typeof(a) for a in args))
    return dispatcher if overload is None else overload.entry_point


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
    for i in range(3):
        ctrl[i] = duty[i]
    t = time
    for _ in range(nstep):
        if split:  # mj_step's work in dm_control's order: positions current at the end
            _mj_step2(model_ptr, data_ptr)
            _mj_step1(model_ptr, data_ptr)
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
    worst = 0.0
    n_loops = index[7]
    for r in range(n_loops):
        s1 = index[8 + 2 * r]
        s2 = index[9 + 2 * r]
        g0 = site_xpos[s1, 0] - site_xpos[s2, 0]
        g1 = site_xpos[s1, 1] - site_xpos[s2, 1]
        g2 = site_xpos[s1, 2] - site_xpos[s2, 2]
        worst = max(worst, g0 * g0 + g1 * g1 + g2 * g2)
    out[OUT_MISFIT] = math.sqrt(worst)
    w, x, y, z = qpos[p + 3], qpos[p + 4], qpos[p + 5], qpos[p + 6]
    out[OUT_ROTATION] = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))
    out[OUT_BAD] = warnings[_W0] + warnings[_W1] + warnings[_W2] - bad0

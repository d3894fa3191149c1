"""N simulated robots stepped together: one compiled model, one ``MjData`` per robot.

:class:`BatchPlant` is the batched form of :class:`~falcon_twin.plant.core.Plant` for the
vector environments: the model is built once by a :class:`Plant` (same build keywords, same
keyframe ``home``), every robot gets its own ``MjData`` of that model, and :meth:`step` runs
one control period of every (selected) robot in one compiled call, the robots spread over the
CPU cores with numba's ``prange``. Each robot's period is :func:`falcon_twin.plant.fast.period`
itself (``mj_step`` through ctypes, the encoder after every physics step, the ground truth),
so a robot of the batch steps exactly as a lone :class:`Plant` of the same ``pwm`` stage does
(``"ideal"``: the duty as given, clipped to +-1; ``"analogWrite"``: quantised as the board
applies it, :func:`~falcon_twin.plant.core.duty_to_pwm` then
:func:`~falcon_twin.plant.board.pwm_duty`). ``tests/test_envs_vec.py`` checks that.

MuJoCo's ``mj_step`` may run concurrently on different ``MjData`` of one ``MjModel`` (the model
is read only); each thread steps its own robots. :func:`robot_period` (one robot's period) and
:func:`robot_home` (:meth:`BatchPlant.home_one`: the keyframe reset and ``mj_forward``, also
through ctypes) let a caller's compiled loop step and restart robots itself
(:mod:`falcon_twin.envs.track_fast`).

Arrays (``n`` robots, SI units): ``counts (n, 3)`` int64, ``duty (n, 3)``, ``time (n,)`` s and
:attr:`out` ``(n, fast.OUT_SIZE)`` (per robot the layout of :mod:`falcon_twin.plant.fast`:
time, true theta1 (3) rad, true theta1_dot (3) rad/s, platform xyz (3) m, loop misfit m,
platform rotation rad, currents (3) A, bad-state warnings raised in the period, physics steps
after which the loops were projected, :func:`falcon_twin.plant.fast.close_loops`). The robots
take the loop projection of their :class:`Plant` (``loop_gate``, ``loop_stop_gate`` among
``plant_kwargs``).
"""

from __future__ import annotations

import ctypes

import mujoco
import numba
import numpy as np
from numba import prange
from numba.typed import List

from falcon_twin.encoder import QuadratureEncoder, SingleChannelEncoder
from falcon_twin.params import FalconParams
from falcon_twin.plant import fast
from falcon_twin.plant.board import pwm_duty
from falcon_twin.plant.core import PWM_MODES, Plant, duty_to_pwm

__all__ = ["BatchPlant", "robot_home", "robot_period"]


# MuJoCo's C functions of a reset, through ctypes as fast.period calls mj_step
_mj_resetDataKeyframe = fast._lib.mj_resetDataKeyframe
_mj_resetDataKeyframe.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
_mj_resetDataKeyframe.restype = None
_mj_forward = fast._lib.mj_forward
_mj_forward.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
_mj_forward.restype = None


@numba.njit(cache=False, nogil=True)  # calls C through ctypes pointers
def robot_home(r, model_ptr, data_ptrs, key, key_time, ctrl, duty, time, counts, angle,
               direction, last_edge):
    """:meth:`BatchPlant.home_one` of robot ``r`` (int64), compiled: the keyframe ``key``
    (its time ``key_time`` s) at rest, ``mj_forward``, zero duty, the encoder zeroed there
    (as :meth:`Plant.home <falcon_twin.plant.core.Plant.home>`)."""
    _mj_resetDataKeyframe(model_ptr, data_ptrs[r], key)
    _mj_forward(model_ptr, data_ptrs[r])
    c = ctrl[r]
    for i in range(c.shape[0]):
        c[i] = 0.0
    time[r] = key_time  # data.time after the keyframe reset
    # falcon_twin.encoder.Encoder.reset / SingleChannelEncoder.reset
    for i in range(3):
        duty[r, i] = 0.0
        counts[r, i] = 0
        angle[r, i] = 0.0
        direction[r, i] = 1
        last_edge[r, i] = key_time


@numba.njit(cache=False, nogil=True)  # fast.period calls C through ctypes pointers
def robot_period(r, model_ptr, data_ptrs, nstep, timestep, kind, index, config, duty, time,
                 ctrl, qpos, qvel, site_xpos, warnings, counts, angle, direction, last_edge,
                 out):
    """One control period of robot ``r`` (int64) of the batch: :func:`fast.period` on its
    rows of the arrays of :meth:`BatchPlant.kernel_args` (without ``active``); its time
    advances. For compiled callers that step the robots in their own loop."""
    fast.period(nstep, time[r], duty[r], duty[r], out[r], model_ptr, data_ptrs[r], timestep,
                kind, index, config, ctrl[r], qpos[r], qvel[r], site_xpos[r], warnings[r],
                counts[r], angle[r], direction[r], last_edge[r])
    time[r] = out[r, fast.OUT_TIME]


def _periods(model_ptr, data_ptrs, active, nstep, timestep, kind, index, config, duty, time,
             ctrl, qpos, qvel, site_xpos, warnings, counts, angle, direction, last_edge, out):
    # one control period of every active robot (robot_period each)
    for j in prange(len(data_ptrs)):
        r = np.int64(j)  # a typed List takes a signed index
        if active[r]:
            robot_period(r, model_ptr, data_ptrs, nstep, timestep, kind, index, config, duty,
                         time, ctrl, qpos, qvel, site_xpos, warnings, counts, angle, direction,
                         last_edge, out)


# nogil: a caller may run Python (other robots' resets) on another thread meanwhile
_periods_parallel = numba.njit(parallel=True, cache=False, nogil=True)(_periods)
_periods_serial = numba.njit(cache=False, nogil=True)(_periods)


class BatchPlant:
    """``n`` robots of ``params`` (see the module docstring).

    Parameters
    ----------
    params : the robot.
    n : number of robots (>= 1).
    encoder : ``"auto"``, ``"quadrature"`` or ``"single"`` (every robot the same kind).
    pwm : ``"ideal"`` (default) or ``"analogWrite"``, the PWM stage of :class:`Plant`.
    parallel : spread the robots over numba's threads (default: when ``n > 1``).
    plant_kwargs : further keywords of :class:`~falcon_twin.plant.core.Plant` that build the
        model (``mass_model``, ``probe``, ``home``, ``timestep``, ``integrator``,
        ``model_kwargs``) or set the loop projection (``loop_gate``, ``loop_stop_gate``).

    Attributes: ``model`` (shared), ``datas`` (``n`` MjData), ``plant`` (the :class:`Plant`
    that built the model; robot 0 is its ``data``), ``index``, ``home_theta1`` (3,) rad,
    ``encoder`` (robot 0's encoder, for its constants), ``timestep`` s.
    """

    def __init__(self, params: FalconParams, n: int, *, encoder: str = "auto",
                 pwm: str = "ideal", parallel: bool | None = None, **plant_kwargs) -> None:
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise ValueError(f"n must be a positive integer, got {n!r}")
        for bad in ("fast", "model", "data"):
            if bad in plant_kwargs:
                raise ValueError(f"BatchPlant does not take {bad!r} (the model is built once)")
        if pwm not in PWM_MODES:
            raise ValueError(f"pwm must be one of {PWM_MODES}, got {pwm!r}")
        self.pwm = pwm
        plant = Plant(params, encoder=encoder, pwm=pwm, **plant_kwargs)
        if type(plant.encoder) not in (QuadratureEncoder, SingleChannelEncoder):
            raise ValueError(f"encoder must be 'auto', 'quadrature' or 'single', got {encoder!r}")
        self.params, self.n, self.plant = params, int(n), plant
        self.model = plant.model
        self.datas = [plant.data] + [mujoco.MjData(self.model) for _ in range(self.n - 1)]
        self.index, self.home_theta1 = plant.index, plant.home_theta1
        self.encoder, self.timestep = plant.encoder, plant.timestep
        self._key = int(plant._key)
        self._key_time = float(self.model.key_time[self._key])
        self.kind = plant._kind
        self._index, self._config = plant._index, plant._config
        self.counts = np.zeros((self.n, 3), dtype=np.int64)
        self._angle = np.zeros((self.n, 3))
        self._direction = np.ones((self.n, 3), dtype=np.int64)
        self._last_edge = np.zeros((self.n, 3))
        self.duty = np.zeros((self.n, 3))
        self.time = np.zeros(self.n)
        self.out = np.zeros((self.n, fast.OUT_SIZE))
        self._ptrs = np.array([d._address for d in self.datas], dtype=np.int64)
        self._views = tuple(List([getattr(d, f) for d in self.datas])
                            for f in ("ctrl", "qpos", "qvel", "site_xpos"))
        self._warnings = List([d.warning.number for d in self.datas])
        d0 = self.datas[0]
        self._one_views = (d0.ctrl, d0.qpos, d0.qvel, d0.site_xpos, d0.warning.number)
        if parallel is None:
            parallel = self.n > 1
        self._kernel = _periods_parallel if parallel else _periods_serial
        self._all = np.ones(self.n, dtype=bool)
        self.home()

    def home(self, robots=None) -> None:
        """Reset robots (indices, a boolean mask ``(n,)``, or None: all) to the home keyframe at
        rest with zero duty, and zero their encoders there (as :meth:`Plant.home`)."""
        if robots is None:
            sel = range(self.n)
        else:
            sel = np.asarray(robots)
            sel = np.flatnonzero(sel) if sel.dtype == bool else sel.reshape(-1)
        for r in sel:
            self.home_one(int(r))

    def home_one(self, r: int) -> None:
        """:meth:`home` of robot ``r`` alone."""
        robot_home(np.int64(r), *self.home_args())

    def home_args(self) -> tuple:
        """The arguments of :func:`robot_home` after the robot's index."""
        return (self.model._address, self._ptrs, self._key, self._key_time, self._views[0],
                self.duty, self.time, self.counts, self._angle, self._direction,
                self._last_edge)

    def step(self, duty, nstep: int, active=None) -> np.ndarray:
        """Hold ``duty`` ``(n, 3)`` (clipped to +-1, through the PWM stage) for ``nstep``
        physics steps on every robot (or on those of the boolean mask ``active`` ``(n,)``);
        returns :attr:`out` ``(n, OUT_SIZE)``, updated in place for the stepped robots. A
        robot whose ``out[:, fast.OUT_BAD]`` is positive diverged (MuJoCo reset its state).
        ``step`` is :meth:`set_duty` then :meth:`advance`."""
        self.set_duty(duty)
        return self.advance(nstep, active)

    def set_duty(self, duty) -> None:
        """The duty ``(n, 3)`` of the next :meth:`advance`, through the PWM stage."""
        if self.pwm == "analogWrite":
            self.duty[:] = pwm_duty(duty_to_pwm(duty))
        else:
            np.clip(duty, -1.0, 1.0, out=self.duty)

    def advance(self, nstep: int, active=None) -> np.ndarray:
        """``nstep`` physics steps of the robots of ``active`` (all: None) with the duty held;
        the compiled call releases the GIL, and touches only the rows of those robots."""
        if self.n == 1:  # one robot: its period directly, without the typed lists
            if active is None or active[0]:
                self._one(nstep)
            return self.out
        self._kernel(*self.kernel_args(nstep, active))
        return self.out

    def _one(self, nstep: int) -> None:
        d = self.datas[0]
        fast.period(int(nstep), self.time[0], self.duty[0], self.duty[0], self.out[0],
                    self.model._address, d._address, self.timestep, self.kind, self._index,
                    self._config, *self._one_views, self.counts[0], self._angle[0],
                    self._direction[0], self._last_edge[0])
        self.time[0] = self.out[0, fast.OUT_TIME]

    @property
    def kernel(self):
        """The compiled period of the robots (parallel or serial, as built); a caller that
        fuses it into its own compiled code calls it with :meth:`kernel_args`."""
        return self._kernel

    def kernel_args(self, nstep: int, active=None) -> tuple:
        """The arguments of :attr:`kernel` for ``nstep`` physics steps of ``active``."""
        return (self.model._address, self._ptrs, self._all if active is None else active,
                int(nstep), self.timestep, self.kind, self._index, self._config, self.duty,
                self.time, *self._views, self._warnings, self.counts, self._angle,
                self._direction, self._last_edge, self.out)

"""The simulated Falcon below the Backend interface: model, motor, PWM, encoders, truth.

:class:`Plant` is the one home of the simulated robot. It owns

- the compiled model of :func:`falcon_twin.model.build` and its ``MjData`` (or a pair it is
  given: the dm_control physics attaches to its own), reset to the keyframe built from the
  analytic IGM (:meth:`Plant.home`) or placed at any pose (:meth:`Plant.set_pose`);
- the DC motor: the model's actuators realise the motor law of :mod:`falcon_twin.motor`
  exactly with ``ctrl = duty`` (30 V supply, back-EMF, winding resistance, current limit,
  cable ratio; thesis 5.2), so the plant only writes the duty;
- the PWM stage: ``pwm="ideal"`` (default) applies the duty as given (clipped to +-1); with
  ``pwm="analogWrite"`` a duty is quantised as the board receives it (``round(255 u)``, the
  host's SET_PWM rule) and applied as Arduino ``analogWrite`` puts it on the pin
  (:func:`falcon_twin.plant.board.pwm_duty`: 8-bit fast PWM, duty ``(k + 1) / 256``);
  :meth:`Plant.write_pwm` takes the board's integer pwm directly, in either mode;
- the encoders (:mod:`falcon_twin.encoder`: quadrature, or the single channel counting with
  the sign of the duty in force, thesis 5.4), fed the motor-shaft angles after every physics
  step;
- the external force on the platform (:meth:`Plant.apply_force`);
- ground truth (:class:`Sample`: true angles and rates, platform position, loop misfit,
  platform rotation, motor current) and divergence detection: MuJoCo resets a state that
  blew up by itself; :meth:`Plant.step` raises :class:`DivergenceError` when it did.

Stepping: :meth:`Plant.step` holds the duty for ``nstep`` physics steps and returns the
:class:`Sample` at the end. ``fast=True`` (default) runs the whole call as one compiled kernel
(:mod:`falcon_twin.plant.fast`: MuJoCo's C ``mj_step`` through ctypes, the encoder update and
the truth in numba); ``fast=False`` is the plain Python reference, and the two agree exactly
(``tests/test_plant.py``). An encoder of another class than the two of
:mod:`falcon_twin.encoder` always takes the reference path.

Shapes: every per-motor array is ``(3,)``; counts are int64; SI units (rad, rad/s, m, N, A, s).

Example::

    plant = Plant(FalconParams.preset("novint"))      # compiled, at home, encoders zeroed
    for _ in range(1000):
        plant.write([0.1, 0.0, -0.1])                  # duty held until changed
        s = plant.step(1)                              # one 1 ms physics step
    s.counts, s.theta1, s.platform_xyz, s.loop_misfit
"""

from __future__ import annotations

import math
from typing import NamedTuple

import mujoco
import numpy as np

from falcon_twin import kinematics
from falcon_twin.encoder import Encoder, QuadratureEncoder, SingleChannelEncoder, make_encoder
from falcon_twin.model import (
    MASS_MODELS,
    ModelIndex,
    build,
    limited_hinges,
    names,
    qpos_from_angles,
    set_platform_force,
)
from falcon_twin.params import FalconParams
from falcon_twin.plant import fast
from falcon_twin.plant.board import pwm_duty
from falcon_twin.plant.fast import (
    LOOP_GATE,
    LOOP_STOP_GATE,
    OUT_BAD,
    OUT_CURRENT,
    OUT_MISFIT,
    OUT_PROJECTED,
    OUT_ROTATION,
    OUT_SIZE,
    OUT_THETA1,
    OUT_THETA1_DOT,
    OUT_TIME,
    OUT_XYZ,
    QUADRATURE,
    SINGLE,
    load_callbacks,
)
from falcon_twin.protocol import PWM_MAX

__all__ = ["Plant", "Sample", "DivergenceError", "PWM_MODES", "duty_to_pwm", "resolve_encoder"]

#: how :meth:`Plant.write` turns a duty into what the motor gets
PWM_MODES = ("analogWrite", "ideal")
#: the duty of every board pwm -255..255, index pwm + 255 (a table of pwm_duty, for speed)
_DUTY = pwm_duty(np.arange(-PWM_MAX, PWM_MAX + 1)).tolist()
_new_tuple = tuple.__new__
#: the (3,) fields of the compiled period's ``out`` (:mod:`falcon_twin.plant.fast`)
_THETA1, _THETA1_DOT, _XYZ, _CURRENT = (slice(k, k + 3) for k in (
    OUT_THETA1, OUT_THETA1_DOT, OUT_XYZ, OUT_CURRENT))
_BAD = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC)


class DivergenceError(RuntimeError):
    """MuJoCo found a non-finite or huge state during a step and reset it."""


class Sample(NamedTuple):
    """The plant at one instant (after :meth:`Plant.step`, or :meth:`Plant.sample`)."""

    time: float  # s, simulation time
    counts: np.ndarray  # (3,) int64, encoder counts since homing
    duty: np.ndarray  # (3,) duty on the motors in [-1, 1] (after the PWM stage)
    theta1: np.ndarray  # (3,) rad, true actuated angles
    theta1_dot: np.ndarray  # (3,) rad/s, true joint rates
    platform_xyz: np.ndarray  # (3,) m, true platform point p, base frame
    loop_misfit: float  # m, largest distance between the two balls of any loop
    platform_rotation: float  # rad, platform rotation from its home orientation
    current: np.ndarray  # (3,) A, armature currents (falcon_twin.motor.current)


def duty_to_pwm(duty) -> np.ndarray:
    """The board's integer pwm ``(...)`` in ``[-255, 255]`` for a duty in [-1, 1] (clipped),
    rounded as the host rounds a SET_PWM command (:class:`~falcon_twin.backends.serial.
    SerialBackend`: ``round(255 u)``, half to even)."""
    return np.round(np.clip(np.asarray(duty, dtype=float), -1.0, 1.0) * PWM_MAX).astype(np.int64)


def _to_pwm(values: list) -> list:
    """:func:`duty_to_pwm` of three Python floats (``round`` is half to even, as ``np.round``),
    several times faster than numpy on three values."""
    return [round(min(max(x, -1.0), 1.0) * PWM_MAX) for x in values]


class Plant:
    """The simulated robot (see the module docstring).

    Parameters
    ----------
    params : the robot.
    mass_model, probe, home, timestep, integrator : passed to :func:`falcon_twin.model.build`
        (``home``: the platform point of the home keyframe, m; ``timestep`` s).
    encoder : ``"auto"`` (``params.encoder_quadrature`` decides), ``"quadrature"``,
        ``"single"`` or an :class:`~falcon_twin.encoder.Encoder` instance.
    pwm : ``"ideal"`` or ``"analogWrite"`` (the board's 8-bit output stage); see
        :meth:`write`.
    fast : run :meth:`step` compiled (numba) instead of the plain Python reference.
    loop_gate : m, project the loops closed after every physics step whose largest loop
        misfit exceeds it (:func:`falcon_twin.plant.fast.close_loops`; default
        :data:`~falcon_twin.plant.fast.LOOP_GATE`, 8e-6 m); None: never (plain MuJoCo
        stepping, as ``mujoco.mj_step``; misfit up to 6e-5 m at stop impacts). Not with
        RK4 (its misfit stays near 2e-6 m).
    loop_stop_gate : m, the gate instead after a step that leaves a joint at or past its
        stop (a joint-limit row; default :data:`~falcon_twin.plant.fast.LOOP_STOP_GATE`,
        5e-6 m; never above ``loop_gate``; with ``loop_gate=None`` never either).
    model_kwargs : further keywords of :func:`falcon_twin.model.build` (``gravity``,
        ``knee_mass``, ``loops``).
    model, data : an already compiled ``MjModel`` of ``build(params, ...)`` and its
        ``MjData`` to drive instead of compiling one (the dm_control physics passes its
        own); the build keywords are then unused.

    Attributes: ``model``, ``data``, ``index`` (:class:`~falcon_twin.model.ModelIndex`),
    ``encoder``, ``timestep`` (s), ``home_theta1`` (3,) rad, the motor angles the counts are
    relative to, ``loop_gate`` (m, inf: never), ``loop_stop_gate`` (m), ``loop_projections``
    (physics steps after which the loops were projected, since construction).

    Each physics step is ``mj_step``'s work split as dm_control steps: ``mj_step2`` (forces,
    accelerations, integration) then ``mj_step1`` (positions and velocities of the new state),
    bit for bit the states of ``mj_step`` and leaving the positions current for the truth and
    for rendering, at no extra cost (RK4, which ``mj_step2`` does not integrate, takes
    ``mj_step`` and ``mj_kinematics``). So a step starts from the position and velocity
    stages of the state it finds: after editing ``data.qpos``/``qvel`` by hand, call
    :meth:`forward` (:meth:`home` and :meth:`set_pose` do).
    """

    def __init__(
        self,
        params: FalconParams,
        *,
        mass_model: str = "realistic",
        probe: bool = False,
        home=None,
        timestep: float = 0.001,
        integrator: str = "implicitfast",
        encoder: str | Encoder = "auto",
        pwm: str = "ideal",
        fast: bool = True,
        loop_gate: float | None = LOOP_GATE,
        loop_stop_gate: float = LOOP_STOP_GATE,
        model_kwargs: dict | None = None,
        model: mujoco.MjModel | None = None,
        data: mujoco.MjData | None = None,
    ) -> None:
        if mass_model not in MASS_MODELS:
            raise ValueError(f"mass_model must be one of {MASS_MODELS}, got {mass_model!r}")
        if pwm not in PWM_MODES:
            raise ValueError(f"pwm must be one of {PWM_MODES}, got {pwm!r}")
        if not timestep > 0:
            raise ValueError(f"timestep must be positive, got {timestep!r} s")
        if loop_gate is not None and not loop_gate >= 0:
            raise ValueError(f"loop_gate must be >= 0 m or None, got {loop_gate!r}")
        if not loop_stop_gate >= 0:
            raise ValueError(f"loop_stop_gate must be >= 0 m, got {loop_stop_gate!r}")
        if (model is None) != (data is None):
            raise ValueError("model and data go together: pass both or neither")
        self.params = params
        self.pwm = pwm
        self.fast = bool(fast)
        self.encoder = resolve_encoder(encoder, params)
        if model is None:
            spec = build(params, mass_model, probe, home=home, timestep=timestep,
                         integrator=integrator, **dict(model_kwargs or {}))
            model = spec.compile()
            data = mujoco.MjData(model)
        self.model, self.data = model, data
        self._ctrl = data.ctrl  # a live view
        self.timestep = float(model.opt.timestep)
        self.index = ModelIndex.of(model)
        self.home_theta1 = model.qpos0[self.index.motor_qpos].copy()
        self._key = model.key(names.HOME_KEY).id
        # mj_step2 integrates with Euler or implicit only: RK4 takes mj_step
        self._split = model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4
        self.loop_gate = math.inf if loop_gate is None else float(loop_gate)
        self.loop_stop_gate = (math.inf if loop_gate is None
                               else min(self.loop_gate, float(loop_stop_gate)))
        self.loop_projections = 0
        load_callbacks()  # before close_loops or period compile (they bake them in)
        hinges = limited_hinges(model)
        #: the loop site pairs etc. (layout of falcon_twin.plant.fast's ``index``)
        self._index = np.concatenate([
            self.index.motor_qpos, self.index.motor_dof,
            [self.index.platform_qpos, len(self.index.loop_sites)],
            self.index.loop_sites.reshape(-1), [len(hinges)],
            model.jnt_qposadr[hinges]]).astype(np.int64)
        #: the gates of fast.close_loops and the hinges' (lo, hi, margin) (``config`` from 12)
        self._gates = np.concatenate([
            [self.loop_gate, self.loop_stop_gate],
            np.column_stack([model.jnt_range[hinges], model.jnt_margin[hinges]]).reshape(-1)])
        self._duty = np.zeros(3)
        #: the board pwm (3,) last written (by :meth:`write` with ``pwm="analogWrite"``, or
        #: :meth:`write_pwm`); None after an ideal :meth:`write`
        self.pwm_out: list[int] | None = None
        self._setup_fast()
        self.home()

    # -- state ----------------------------------------------------------------------------
    def home(self) -> Sample:
        """Reset to the home keyframe at rest (time 0, no force, zero duty) and zero the
        encoders there (homing)."""
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, self._key)
        mujoco.mj_forward(m, d)
        self._duty = np.zeros(3)
        self.pwm_out = [0, 0, 0] if self.pwm == "analogWrite" else None
        d.ctrl[:] = 0.0
        self.zero_encoders()
        return self.sample()

    def forward(self) -> None:
        """``mj_forward``: recompute everything from ``data``'s state after editing it by hand."""
        mujoco.mj_forward(self.model, self.data)

    def zero_encoders(self) -> None:
        """Zero the counts at the current pose (homing, for a caller that reset the data
        itself); later counts are relative to :attr:`home_theta1`."""
        self.encoder.reset(float(self.data.time))
        self._bind()

    def set_pose(self, xyz) -> Sample:
        """Place the robot at rest at the analytic pose (IGM) of platform point ``xyz`` (3,) m;
        the counts become those of that pose relative to home, as if counted without error.
        Raises ``ValueError`` (naming the point in mm) for a point out of reach."""
        xyz = np.asarray(xyz, dtype=float)
        ik = kinematics.inverse_point(self.params, xyz)  # ValueError naming the point in mm
        m, d = self.model, self.data
        d.qpos[:] = qpos_from_angles(m, xyz, ik.theta1, ik.theta2, ik.theta3)[0]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self.encoder.set(self.params.cable_ratio * (ik.theta1 - self.home_theta1), d.time)
        self._bind()
        return self.sample()

    def apply_force(self, force, torque=None) -> None:
        """An external force (3,) N (and torque (3,) N m) on the platform, at its origin, base
        frame (:func:`falcon_twin.model.set_platform_force`); stays until changed."""
        set_platform_force(self.data, self.index, force, torque)

    # -- commands -------------------------------------------------------------------------
    @property
    def duty(self) -> np.ndarray:
        """The duty (3,) on the motors now."""
        return self._duty.copy()

    def write(self, duty) -> np.ndarray:
        """Hold ``duty`` (3,) in [-1, 1] (clipped) on the motors (``data.ctrl``) from now on; with
        ``pwm="analogWrite"`` quantised as the board gets and applies it
        (:func:`duty_to_pwm`, then :meth:`write_pwm`; the pwm is kept in :attr:`pwm_out`).
        Returns the duty applied (3,)."""
        u = np.asarray(duty, dtype=float)
        values = u.tolist() if u.shape == (3,) else None
        if values is None or not all(map(math.isfinite, values)):  # scalar checks: (3,) only
            raise ValueError(f"duty must be a finite (3,) vector, got {duty!r}")
        return self.write_checked(values)

    def write_checked(self, values: list, duty: np.ndarray | None = None) -> np.ndarray:
        """:meth:`write` of three finite Python floats the caller has checked (a validated
        :class:`~falcon_twin.backends.base.Command`'s ``value.tolist()``), without checking
        them again. ``duty``: the same values as a float (3,) array (the Command's
        ``value``), copied where nothing is clipped (cheaper than an array of the list)."""
        if self.pwm == "analogWrite":
            self.pwm_out = _to_pwm(values)
            return self._hold(np.array([_DUTY[k + PWM_MAX] for k in self.pwm_out]))
        self.pwm_out = None
        if not (-1.0 <= min(values) and max(values) <= 1.0):  # clipped
            return self._hold(np.array([min(max(x, -1.0), 1.0) for x in values]))
        return self._hold(np.array(values) if duty is None else duty.copy())

    def write_pwm(self, pwm) -> np.ndarray:
        """Hold the board's integer ``pwm`` (3,) in [-255, 255] on the motors: the duty
        ``analogWrite`` gives (:func:`falcon_twin.plant.board.pwm_duty`). Returns it."""
        p = np.asarray(pwm)
        values = p.tolist() if p.shape == (3,) else None
        if values is None or not all(math.isfinite(v) and v == int(v) and abs(v) <= PWM_MAX
                                     for v in values):
            raise ValueError(f"pwm must be three integers within +-{PWM_MAX}, got {pwm!r}")
        self.pwm_out = [int(v) for v in values]
        return self._hold(np.array([_DUTY[k + PWM_MAX] for k in self.pwm_out]))

    def _hold(self, duty: np.ndarray) -> np.ndarray:
        """Hold ``duty``, a fresh float (3,) array the plant keeps (never changed in place)."""
        self._duty = duty
        self._ctrl[:] = duty
        return duty.copy()

    # -- stepping -------------------------------------------------------------------------
    def step(self, nstep: int = 1, *, count_dir=None, check: bool = True) -> Sample:
        """``nstep`` physics steps with the duty held, the encoders fed after each; returns
        the :class:`Sample` at the end. ``count_dir`` (3,) +-1: the direction a
        single-channel encoder counts with (the board's latch,
        :attr:`~falcon_twin.plant.board.BoardVelocityLoop.count_dir`); default the sign of
        the duty. Raises :class:`DivergenceError` when MuJoCo had to reset a blown-up state
        on the way (``check=False``: left to the caller, who can read ``data.warning``)."""
        # the single channel counts with the sign of this (the encoders take np.sign of it)
        if count_dir is None:
            sign = self._duty
        else:
            sign = np.ascontiguousarray(count_dir, dtype=float)
        if self.fast and self._kernel is not None:  # the compiled twin of what follows
            out = np.empty(OUT_SIZE)
            self._kernel(int(nstep), self.data.time, self._duty, sign, out, *self._bound)
            scalars = out.tolist()  # the scalars as Python floats, in one call
            time = scalars[OUT_TIME]
            if scalars[OUT_PROJECTED]:
                self.loop_projections += int(scalars[OUT_PROJECTED])
            if scalars[OUT_BAD] > 0:  # out[0], the time, is data.time unless MuJoCo reset it
                if check:
                    self._diverged()
                time = out[OUT_TIME] = float(self.data.time)
            # Sample(...) without its Python-level __new__ (the fields in their order)
            return _new_tuple(Sample, (
                time, self._counts.copy(), self._duty.copy(), out[_THETA1], out[_THETA1_DOT],
                out[_XYZ], scalars[OUT_MISFIT], scalars[OUT_ROTATION], out[_CURRENT]))
        m, d = self.model, self.data
        bad = self._bad_warnings()
        d.ctrl[:] = self._duty
        n = self.params.cable_ratio
        motor_qpos = self.index.motor_qpos
        gates = self._gates
        for _ in range(nstep):
            if self._split:  # mj_step's work in dm_control's order (see the class docstring)
                mujoco.mj_step2(m, d)
                mujoco.mj_step1(m, d)
                if gates[0] < math.inf:  # the compiled period's projection, the same function
                    self.loop_projections += fast.close_loops(
                        m._address, d._address, d.qpos, d.qvel, d.site_xpos, self._index,
                        gates, 0)
            else:
                mujoco.mj_step(m, d)
            self.encoder.update(n * (d.qpos[motor_qpos] - self.home_theta1), sign, d.time)
        self._bind()
        if check and self._bad_warnings() > bad:
            self._diverged()
        return self.sample()

    def sample(self) -> Sample:
        """The plant now (plain Python; positions recomputed with ``mj_kinematics``)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)  # positions of the current qpos (mj_step leaves them stale)
        idx = self.index
        qd = d.qvel[idx.motor_dof].copy()
        sites = idx.loop_sites
        gap = d.site_xpos[sites[:, 0]] - d.site_xpos[sites[:, 1]]
        misfit = math.sqrt(float((gap * gap).sum(axis=1).max())) if len(sites) else 0.0
        p = idx.platform_qpos
        w, x, y, z = d.qpos[p + 3:p + 7]
        # falcon_twin.motor.current: V = R i + k_e omega (5.2), clipped to the driver limit
        omega_m = self.params.cable_ratio * qd
        current = np.clip((np.clip(self._duty, -1.0, 1.0) * self.params.supply_voltage
                           - self.params.k_t * omega_m) / self.params.R_m,
                          -self.params.i_max, self.params.i_max)
        return Sample(
            time=float(d.time),
            counts=self.encoder.counts.copy(),
            duty=self._duty.copy(),
            theta1=d.qpos[idx.motor_qpos].copy(),
            theta1_dot=qd,
            platform_xyz=d.qpos[p:p + 3].copy(),
            loop_misfit=misfit,
            platform_rotation=2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w)),
            current=current,
        )

    def loop_check(self) -> tuple[float, bool]:
        """The largest loop misfit (m) of the current ``qpos``, and whether a physics step
        that ended here would be projected: :func:`falcon_twin.plant.fast.close_loops`'s test
        (above ``loop_gate``, or above ``loop_stop_gate`` with a ranged hinge at its stop).
        For states stepped elsewhere (a ``mujoco.rollout`` of this model)."""
        mujoco.mj_kinematics(self.model, self.data)
        misfit = float(fast.loop_misfit(self.data.site_xpos, self._index))
        stop = bool(fast.at_a_stop(self.data.qpos, self._index, self._gates, 2))
        return misfit, misfit > self.loop_gate or (stop and misfit > self.loop_stop_gate)

    @property
    def counts(self) -> np.ndarray:
        """Encoder counts (3,) int64 since homing."""
        return self.encoder.counts.copy()

    # -- internals ------------------------------------------------------------------------
    def _bad_warnings(self) -> int:
        number = self.data.warning.number
        return int(number[_BAD[0]] + number[_BAD[1]] + number[_BAD[2]])

    def _diverged(self) -> None:
        raise DivergenceError(
            f"the simulation diverged near t = {float(self.data.time):.4f} s (MuJoCo found a "
            "non-finite or huge state and reset it); home() to restart")

    def _setup_fast(self) -> None:
        """The compiled path's constant arrays (see :mod:`falcon_twin.plant.fast`)."""
        self._kernel = None
        kind = type(self.encoder)
        if kind not in (QuadratureEncoder, SingleChannelEncoder):
            return  # an encoder of its own: the reference path only
        p, e = self.params, self.encoder
        self._kind = QUADRATURE if kind is QuadratureEncoder else SINGLE
        self._config = np.array([
            *self.home_theta1, p.cable_ratio, e.pitch, getattr(e, "phase", 0.0),
            getattr(e, "rest_time", 0.0), p.supply_voltage, p.k_t, p.R_m, p.i_max,
            float(self._split), *self._gates])
        self._unused = np.zeros(3, dtype=np.int64), np.zeros(3)
        self._kernel = self._first_call
        self._bind()

    def _first_call(self, *args) -> None:
        """The kernel through numba's dispatcher (it compiles on the first call), then from
        now on its compiled entry point (:func:`falcon_twin.plant.fast.entry_point`: every
        argument's type is fixed by construction)."""
        self._kernel = fast.entry_point(fast.period, *args)

    def _bind(self) -> None:
        """The kernel's arguments after ``out``: pointers, constants, the live views of
        ``MjData`` and the encoder's own state arrays, which the kernel updates in place
        (bound again after the reference methods of :mod:`falcon_twin.encoder` replaced
        some of them)."""
        if self._kernel is None:
            return
        e, d = self.encoder, self.data
        if self._kind == SINGLE:
            direction, last_edge = e.direction, e._last_edge
        else:
            direction, last_edge = self._unused
        self._counts = e.counts
        self._bound = (self.model._address, d._address, self.timestep, self._kind,
                       self._index, self._config, d.ctrl, d.qpos, d.qvel, d.site_xpos,
                       d.warning.number, e.counts, e._angle, direction, last_edge)


def resolve_encoder(encoder, params: FalconParams) -> Encoder:
    """The encoder model an ``encoder`` argument names: ``"auto"`` (``params.encoder_quadrature``
    decides), ``"quadrature"``, ``"single"`` (with ``params.encoder_counts_per_turn``), or an
    :class:`~falcon_twin.encoder.Encoder` instance, returned as is."""
    if isinstance(encoder, Encoder):
        return encoder
    if isinstance(encoder, str):
        kind = encoder
        if kind == "auto":
            kind = "quadrature" if params.encoder_quadrature else "single"
        if kind in ("quadrature", "single"):
            return make_encoder(kind, params.encoder_counts_per_turn)
    raise ValueError(
        f"encoder must be 'auto', 'quadrature', 'single' or an Encoder, got {encoder!r}")

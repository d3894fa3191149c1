"""The simulator backend: MuJoCo physics of the generated model behind :class:`Backend`.

Per control period the backend holds the command, advances the physics by
``control_period / timestep`` steps, feeds the motor-shaft angles to the encoder model and
reports what the hardware would see (counts, angles and a velocity estimate from the counts)
plus the simulator's ground truth (true angles and rates, platform position, loop misfit).

- ``Command.pwm(duty)``: the duty in [-1, 1] drives the DC motor model of
  :mod:`falcon_twin.motor` (30 V supply, back-EMF, winding resistance, current limit, cable
  ratio), realised exactly by the model's actuators.
- ``Command.velocity(rad_per_s)``: an on-board PI loop on the encoder velocity estimate, run
  once per control period, with back-EMF feedforward (setpoint / no-load speed), as the
  Arduino firmware would run it.

Encoders: ``"quadrature"`` (ideal up/down counter) or ``"single"`` (one channel, direction
latched from the commanded sign until the motor rests, thesis 5.4); ``"auto"`` follows
``params.encoder_quadrature``. With ``direction_latch=True`` the backend also runs the
firmware's direction latch (:class:`falcon_twin.encoder.DirectionLatch`, ``rest_time``
default ``DEFAULT_REST_MS`` of the protocol): a reversing command is held at zero duty until
the motor has rested, as the board does; ``extra["holding"]`` tells which motors wait. After
:meth:`home` the counting direction is positive, so a first negative command waits
``rest_time``. Under gravity, or moved by the other legs, an unpowered axis may never rest:
its reversal then waits until it lands on a stop (a property of the latch, not of the model).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from falcon_twin import kinematics, motor
from falcon_twin.backends.base import Backend, BackendError, Command, State
from falcon_twin.encoder import DirectionLatch, Encoder, make_encoder
from falcon_twin.model import (
    MASS_MODELS,
    ModelIndex,
    build,
    names,
    qpos_from_angles,
    set_platform_force,
)
from falcon_twin.params import FalconParams
from falcon_twin.protocol import DEFAULT_REST_MS

__all__ = ["SimBackend"]


class SimBackend(Backend):
    """MuJoCo simulation of the Falcon (see the module docstring).

    Parameters
    ----------
    params : the robot.
    mass_model, probe, home, integrator : passed to :func:`falcon_twin.model.build`.
    timestep : physics step, s (the loops' solref follows it).
    control_period : seconds per :meth:`step`; an integer multiple of ``timestep``.
    encoder : ``"auto"``, ``"quadrature"``, ``"single"`` or an :class:`Encoder` instance.
    velocity_window : seconds of count history the velocity estimate differentiates over.
    velocity_gains : ``(kp, ki)`` of the on-board velocity loop, duty per rad/s and
        duty per rad.
    model_kwargs : further keywords of :func:`falcon_twin.model.build` (``gravity``,
        ``knee_mass``, ``loops``).
    direction_latch : hold reversing commands until the motor rests, as the firmware does
        (opt-in: controllers written for an unlatched drive stall on held reversals).
    rest_time : seconds without counts (and at zero output) that count as "at rest".
    """

    def __init__(
        self,
        params: FalconParams,
        *,
        mass_model: str = "realistic",
        probe: bool = False,
        home=None,
        timestep: float = 0.001,
        control_period: float = 0.001,
        encoder: str | Encoder = "auto",
        velocity_window: float = 0.01,
        velocity_gains: tuple[float, float] = (0.05, 1.0),
        integrator: str = "implicitfast",
        model_kwargs: dict | None = None,
        direction_latch: bool = False,
        rest_time: float = DEFAULT_REST_MS * 1e-3,
    ) -> None:
        super().__init__(params, control_period)
        if not timestep > 0:
            raise ValueError(f"timestep must be positive, got {timestep!r}")
        if mass_model not in MASS_MODELS:
            raise ValueError(f"mass_model must be one of {MASS_MODELS}, got {mass_model!r}")
        ratio = control_period / timestep
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"control_period ({control_period!r} s) must be a whole multiple of the "
                f"timestep ({timestep!r} s)"
            )
        if not velocity_window >= control_period:
            raise ValueError(
                f"velocity_window must be at least one control period ({control_period} s), "
                f"got {velocity_window!r}"
            )
        if isinstance(encoder, str):
            kind = encoder
            if kind == "auto":
                kind = "quadrature" if params.encoder_quadrature else "single"
            self._encoder = make_encoder(kind, params.encoder_counts_per_turn)
        elif isinstance(encoder, Encoder):
            self._encoder = encoder
        else:
            raise ValueError(
                f"encoder must be 'auto', 'quadrature', 'single' or an Encoder, got {encoder!r}"
            )
        self._latch = DirectionLatch(3, rest_time) if direction_latch else None
        self.timestep = float(timestep)
        self.substeps = int(round(ratio))
        self.mass_model = mass_model
        self.probe = probe
        self._home_xyz = home
        self.integrator = integrator
        self.model_kwargs = dict(model_kwargs or {})
        self._window = max(1, int(round(velocity_window / control_period)))
        self.velocity_gains = (float(velocity_gains[0]), float(velocity_gains[1]))
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._command = Command.pwm(np.zeros(3))

    # -- lifecycle ----------------------------------------------------------------------
    def _open(self) -> None:
        spec = build(self.params, self.mass_model, self.probe, home=self._home_xyz,
                     timestep=self.timestep, integrator=self.integrator, **self.model_kwargs)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.index = ModelIndex.of(self.model)
        self.home_theta1 = self.model.qpos0[self.index.motor_qpos].copy()
        self._reset()

    def _close(self) -> None:
        self.model = None
        self.data = None

    def _reset(self) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
        mujoco.mj_forward(m, d)
        self._encoder.reset(d.time)
        self._history = np.zeros((self._window + 1, 3), dtype=np.int64)
        self._steps = 0
        self._command = Command.pwm(np.zeros(3))
        self._duty = np.zeros(3)
        self._integral = np.zeros(3)
        self._counts = np.zeros(3, dtype=np.int64)
        self._bad_qacc = _bad_state_warnings(d)
        if self._latch is not None:
            self._latch.reset(self._counts, d.time)

    def _home(self) -> State:
        """Reset the physics to keyframe ``home`` at rest and zero the encoders."""
        self._reset()
        return self._read()

    # -- commands -------------------------------------------------------------------------
    def _write(self, command: Command) -> Command:
        if command.mode == "pwm":
            applied = command.clipped(1.0)
        else:
            applied = command.clipped(motor.no_load_speed(self.params))
            if self._command.mode != "velocity":
                self._integral[:] = 0.0
        self._command = applied
        return applied

    def _velocity_loop(self, theta1_dot: np.ndarray) -> np.ndarray:
        kp, ki = self.velocity_gains
        setpoint = self._command.value
        err = setpoint - theta1_dot
        ff = setpoint / motor.no_load_speed(self.params)  # back-EMF feedforward (5.2)
        duty = ff + kp * err + ki * (self._integral + err * self.control_period)
        unsaturated = np.abs(duty) < 1.0  # anti-windup: integrate only when not saturated
        self._integral[unsaturated] += err[unsaturated] * self.control_period
        return np.clip(duty, -1.0, 1.0)

    # -- stepping -------------------------------------------------------------------------
    def _step(self) -> State:
        m, d = self.model, self.data
        if self._command.mode == "pwm":
            duty = self._command.value
        else:
            duty = self._velocity_loop(self._estimate_velocity())
        if self._latch is not None:
            duty = self._latch.apply(duty, self._counts, d.time)
            if self._command.mode == "velocity":
                self._integral[self._latch.holding] = 0.0  # a held output must not wind up
        self._duty = duty
        d.ctrl[:] = duty
        sign = np.sign(duty)
        n = self.params.cable_ratio
        t_end = d.time + self.substeps * self.timestep
        for _ in range(self.substeps):
            mujoco.mj_step(m, d)
            motor_angle = n * (d.qpos[self.index.motor_qpos] - self.home_theta1)
            self._counts = self._encoder.update(motor_angle, sign, d.time)
        # MuJoCo resets a diverged state by itself (time restarts): detect that cheaply
        suspect = abs(d.time - t_end) > 0.5 * self.timestep or self._steps == 0
        if suspect and _bad_state_warnings(d) > self._bad_qacc:
            self._bad_qacc = _bad_state_warnings(d)
            raise BackendError(
                f"the simulation diverged near t = {self._steps * self.control_period:.4f} s "
                "(MuJoCo found a non-finite or huge state and reset it); home() to restart"
            )
        self._steps += 1
        self._history[self._steps % len(self._history)] = self._counts  # ring buffer
        return self._read()

    def _estimate_velocity(self) -> np.ndarray:
        """Counts differentiated over the last ``velocity_window`` (fewer right after homing)."""
        w = min(self._steps, self._window)
        if w == 0:
            return np.zeros(3)
        size = len(self._history)
        dc = self._history[self._steps % size] - self._history[(self._steps - w) % size]
        return dc / (w * self.control_period * self.params.counts_per_radian)

    def _read(self) -> State:
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)  # positions of the current qpos (mj_step leaves them stale)
        idx = self.index
        theta1 = self.home_theta1 + self._counts / self.params.counts_per_radian
        qd = d.qvel[idx.motor_dof].copy()
        sites = idx.loop_sites
        gap = d.site_xpos[sites[:, 0]] - d.site_xpos[sites[:, 1]]
        misfit = math.sqrt(float((gap * gap).sum(axis=1).max()))
        w, x, y, z = d.qpos[idx.platform_qpos + 3:idx.platform_qpos + 7]
        rotation = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))
        return State(
            time=float(d.time),
            counts=self._counts.copy(),
            theta1=theta1,
            theta1_dot=self._estimate_velocity(),
            command=self._command,
            status=0,
            true_theta1=d.qpos[idx.motor_qpos].copy(),
            true_theta1_dot=qd,
            platform_xyz=d.qpos[idx.platform_qpos:idx.platform_qpos + 3].copy(),
            extra={
                "duty": self._duty.copy(),
                "current": motor.current(self.params, self._duty, qd),
                "loop_misfit": misfit,
                "platform_rotation": rotation,
                "holding": (np.zeros(3, dtype=bool) if self._latch is None
                            else self._latch.holding.copy()),
            },
        )

    # -- simulator-only -------------------------------------------------------------------
    def apply_force(self, force, torque=None) -> None:
        """Apply an external force (3,) N (and torque (3,) N m) on the platform, at its origin
        p, in the base frame; it stays until changed (``apply_force(np.zeros(3))`` clears)."""
        self._require()
        set_platform_force(self.data, self.index, force, torque)

    def set_pose(self, xyz) -> State:
        """Place the robot at rest at the analytic pose (IGM) of platform point ``xyz`` (3,) m;
        encoder counts are set to the counts of that pose relative to home."""
        self._require()
        ik = kinematics.inverse_point(self.params, np.asarray(xyz, dtype=float))
        m, d = self.model, self.data
        q = qpos_from_angles(m, xyz, ik.theta1, ik.theta2, ik.theta3)[0]
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        motor_angle = self.params.cable_ratio * (ik.theta1 - self.home_theta1)
        self._counts = self._encoder.set(motor_angle, d.time)
        self._history[:] = self._counts
        return self._read()


def _bad_state_warnings(data: mujoco.MjData) -> int:
    """How often MuJoCo found a bad qpos/qvel/qacc (it then resets the state by itself)."""
    w = mujoco.mjtWarning
    return sum(int(data.warning[k].number) for k in (w.mjWARN_BADQPOS, w.mjWARN_BADQVEL,
                                                      w.mjWARN_BADQACC))

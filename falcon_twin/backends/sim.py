"""The simulator backend: the plant core (:class:`falcon_twin.plant.Plant`) behind :class:`Backend`.

Per control period the backend holds the command, advances the plant by
``control_period / timestep`` physics steps (the encoders are fed after each) and reports what
the hardware would see (counts, angles and a velocity estimate from the counts) plus the
simulator's ground truth (true angles and rates, platform position, loop misfit).

- ``Command.pwm(duty)``: the duty in [-1, 1] (``pwm="ideal"``, the default, applies it as
  given; ``pwm="analogWrite"`` rounds it to the board's pwm ``round(255 u)`` as the serial
  backend sends it and applies it as ``analogWrite`` does, duty ``(k + 1) / 256``) drives the
  DC motor model of :mod:`falcon_twin.motor`
  (30 V supply, back-EMF, winding resistance, current limit, cable ratio), realised exactly by
  the model's actuators.
- ``Command.velocity(rad_per_s)``: the board's velocity mode, as the firmware runs it
  (:class:`falcon_twin.plant.BoardVelocityLoop`: a tick every 2 ms with the measured dt, the
  10-tick count window, PID with feedforward, saturation at +-255 and only-unwinding
  anti-windup, rounding, and on a single-channel encoder the direction latch, whose direction
  the encoder counts with), whose integer pwm always goes through ``analogWrite``. Setpoints
  are sent in counts/s (``rad/s * counts_per_radian``, as the serial backend does); ``gains``
  are the board's, in its units (SET_GAINS).

Encoders: ``"quadrature"`` (ideal up/down counter) or ``"single"`` (one channel, direction
latched from the commanded sign until the motor rests, thesis 5.4); ``"auto"`` follows
``params.encoder_quadrature``. With ``direction_latch=True`` the backend also runs the
firmware's direction latch in pwm mode (:class:`falcon_twin.encoder.DirectionLatch`,
``rest_time`` default ``DEFAULT_REST_MS`` of the protocol): a reversing command is held at zero
duty until the motor has rested, as the board does; ``extra["holding"]`` tells which motors
wait. After :meth:`home` the counting direction is positive, so a first negative command waits
``rest_time``. Under gravity, or moved by the other legs, an unpowered axis may never rest:
its reversal then waits until it lands on a stop (a property of the latch, not of the model).
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np

from falcon_twin import motor
from falcon_twin.backends.base import Backend, BackendError, Command, State
from falcon_twin.encoder import DirectionLatch, Encoder, SingleChannelEncoder
from falcon_twin.model import MASS_MODELS
from falcon_twin.params import FalconParams
from falcon_twin.plant import (
    DEFAULT_GAINS,
    BoardVelocityLoop,
    DivergenceError,
    Plant,
    Sample,
    duty_to_pwm,
)
from falcon_twin.plant.core import PWM_MODES, resolve_encoder
from falcon_twin.plant.fast import entry_point
from falcon_twin.protocol import DEFAULT_REST_MS, MODE_VELOCITY, PWM_MAX

__all__ = ["SimBackend"]

#: ``extra["holding"]`` without a direction latch (read-only, shared)
_NOT_HOLDING = np.zeros(3, dtype=bool)
_NOT_HOLDING.flags.writeable = False


@numba.njit(cache=True)
def _readout(counts, steps, out, history, window, home, cpr, period):
    """The compiled twin of :meth:`SimBackend._estimate_velocity` and the count angles:
    stores ``counts`` in the ring ``history`` at ``steps``; ``out[:3]`` theta1 from the counts,
    ``out[3:]`` the counts differentiated over ``min(steps, window)`` periods, rad/s."""
    size = history.shape[0]
    row = steps % size
    w = min(steps, window)
    old = (steps - w) % size
    for i in range(3):
        history[row, i] = counts[i]
        out[i] = home[i] + counts[i] / cpr
        out[3 + i] = 0.0 if w == 0 else (history[row, i] - history[old, i]) / (w * period * cpr)


class SimBackend(Backend):
    """MuJoCo simulation of the Falcon (see the module docstring).

    Parameters
    ----------
    params : the robot.
    mass_model, probe, home, integrator : passed to :func:`falcon_twin.model.build`.
    timestep : physics step, s (the loops' solref follows it).
    control_period : seconds per :meth:`step`; an integer multiple of ``timestep``.
    encoder : ``"auto"``, ``"quadrature"``, ``"single"`` or an :class:`Encoder` instance.
    velocity_window : seconds of count history the reported velocity estimate
        (``State.theta1_dot``) differentiates over.
    gains : ``(kp, ki, kd, kff)`` of the board's velocity loop in its units (pwm per count/s,
        per count, per count/s^2, per count/s; SET_GAINS); default the firmware's.
    model_kwargs : further keywords of :func:`falcon_twin.model.build` (``gravity``,
        ``knee_mass``, ``loops``).
    direction_latch : in pwm mode, hold reversing commands until the motor rests, as the
        firmware does (opt-in: controllers written for an unlatched drive stall on held
        reversals). The board's velocity mode always latches on a single-channel encoder.
    rest_time : seconds without counts (and at zero output) that count as "at rest".
    pwm : ``"ideal"`` or ``"analogWrite"`` (the board's 8-bit PWM stage) for pwm commands.
    fast : step the plant with its compiled kernel (:class:`falcon_twin.plant.Plant`).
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
        gains=DEFAULT_GAINS,
        integrator: str = "implicitfast",
        model_kwargs: dict | None = None,
        direction_latch: bool = False,
        rest_time: float = DEFAULT_REST_MS * 1e-3,
        pwm: str = "ideal",
        fast: bool = True,
    ) -> None:
        super().__init__(params, control_period)
        if not timestep > 0:
            raise ValueError(f"timestep must be positive, got {timestep!r}")
        if mass_model not in MASS_MODELS:
            raise ValueError(f"mass_model must be one of {MASS_MODELS}, got {mass_model!r}")
        if pwm not in PWM_MODES:
            raise ValueError(f"pwm must be one of {PWM_MODES}, got {pwm!r}")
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
        if len(gains) != 4:
            raise ValueError(f"gains must be (kp, ki, kd, kff), got {gains!r}")
        self._encoder = resolve_encoder(encoder, params)
        self._latch = DirectionLatch(3, rest_time) if direction_latch else None
        self.rest_time = float(rest_time)
        self.timestep = float(timestep)
        self.substeps = int(round(ratio))
        self.mass_model = mass_model
        self.probe = probe
        self._home_xyz = home
        self.integrator = integrator
        self.model_kwargs = dict(model_kwargs or {})
        self._window = max(1, int(round(velocity_window / control_period)))
        self.gains = tuple(float(g) for g in gains)
        self._cpr = params.counts_per_radian
        self._readout = self._first_readout
        self.pwm = pwm
        self.fast = bool(fast)
        self.plant: Plant | None = None
        self._command = Command.pwm(np.zeros(3))

    @property
    def model(self) -> mujoco.MjModel | None:
        return None if self.plant is None else self.plant.model

    @property
    def data(self) -> mujoco.MjData | None:
        return None if self.plant is None else self.plant.data

    # -- lifecycle ----------------------------------------------------------------------
    def _open(self) -> None:
        self.plant = Plant(self.params, mass_model=self.mass_model, probe=self.probe,
                           home=self._home_xyz, timestep=self.timestep,
                           integrator=self.integrator, encoder=self._encoder, pwm=self.pwm,
                           fast=self.fast, model_kwargs=self.model_kwargs)
        self.index = self.plant.index
        self.home_theta1 = self.plant.home_theta1
        self._board = BoardVelocityLoop(
            3, encoder="single" if isinstance(self._encoder, SingleChannelEncoder)
            else "quadrature", gains=self.gains, rest_ms=int(round(self.rest_time * 1e3)))
        self._reset()

    def _close(self) -> None:
        self.plant = None

    def _reset(self) -> None:
        self._sample = self.plant.home()
        self._encoder_view = None  # theta1, theta1_dot (6,) of the compiled readout
        self._history = np.zeros((self._window + 1, 3), dtype=np.int64)
        # the compiled readout's arguments after (counts, steps, out), fixed until a reset
        self._readout_args = (self._history, self._window, self.home_theta1, self._cpr,
                              self.control_period)
        self._steps = 0
        self._command = Command.pwm(np.zeros(3))
        self._wanted = np.zeros(3)  # the pwm (analogWrite) or duty the command asks for
        self._counts = self._sample.counts
        self._board.begin(0, self._counts)
        if self._latch is not None:
            self._latch.reset(self._counts, 0.0)

    def _home(self) -> State:
        """Reset the physics to keyframe ``home`` at rest and zero the encoders."""
        self._reset()
        return self._read()

    # -- commands -------------------------------------------------------------------------
    def _write(self, command: Command) -> Command:
        if command.mode == "pwm":
            values = command.value.tolist()  # a Command's value is finite, (3,)
            if (self._latch is None and self.pwm == "ideal" and -1.0 <= min(values)
                    and max(values) <= 1.0):  # the common case, in short: held as it is
                self._wanted = self.plant.write_checked(values, command.value)
                self._command = command
                return command
            if self._latch is None:  # held from now on: the periods only step
                duty = self.plant.write_checked(values, command.value)
                wanted = self.plant.pwm_out if self.pwm == "analogWrite" else duty
            elif self.pwm == "analogWrite":
                wanted = duty_to_pwm(command.value)
            else:
                wanted = np.clip(command.value, -1.0, 1.0)
            self._wanted = wanted  # the board pwm (analogWrite) or the duty
            if self.pwm == "analogWrite":  # what the board is sent (SerialBackend's rule)
                applied = Command.pwm([k / PWM_MAX for k in wanted])
            elif -1.0 <= min(values) and max(values) <= 1.0:
                applied = command  # nothing clipped
            else:
                applied = Command.pwm(np.clip(command.value, -1.0, 1.0))
        else:
            applied = command.clipped(motor.no_load_speed(self.params))
            if self._command.mode != "velocity":
                # The board's loop runs in velocity mode only: its tick clock and count
                # window start here, as after a reset (the estimate then averages over the
                # ticks since), and SET_MODE starts the PIDs afresh.
                now = self._now_us()
                self._board.begin(now, self._counts)
                self._board.set_mode(MODE_VELOCITY, now)
            self._board.set_velocity(applied.value * self._cpr)
        self._command = applied
        return applied

    def _first_readout(self, *args) -> None:
        # then the compiled entry point (the argument types are fixed by construction)
        self._readout = entry_point(_readout, *args)

    def _now_us(self) -> int:
        return int(round(float(self.plant.data.time) * 1e6))

    # -- stepping -------------------------------------------------------------------------
    def _step(self) -> State:
        try:
            if self._command.mode == "pwm":
                if self._latch is None:  # the duty held since the write
                    self._sample = sample = self.plant.step(self.substeps)
                else:
                    self._sample = sample = self._pwm_period()
            else:
                self._sample = sample = self._velocity_period()
        except DivergenceError as exc:
            raise BackendError(str(exc)) from None
        self._counts = sample.counts
        self._steps += 1
        if self.fast:
            self._encoder_view = view = np.empty(6)
            self._readout(sample.counts, self._steps, view, *self._readout_args)
        else:
            self._history[self._steps % len(self._history)] = self._counts  # ring buffer
            self._encoder_view = None
        return self._read()

    def _apply(self, wanted: np.ndarray) -> None:
        if self.pwm == "analogWrite":
            self.plant.write_pwm(wanted)
        else:
            self.plant.write(wanted)

    def _pwm_period(self) -> Sample:
        """A pwm period through the direction latch."""
        self._apply(self._latch.apply(self._wanted, self._counts, self._sample.time))
        return self.plant.step(self.substeps)

    def _velocity_period(self) -> Sample:
        """The board's loop polled before every physics step, as the firmware's main loop
        polls it (it ticks every 2 ms)."""
        plant, board = self.plant, self._board
        sample = self._sample
        for _ in range(self.substeps):
            board.poll(self._now_us(), sample.counts)
            plant.write_pwm(board.output)
            sample = plant.step(1, count_dir=board.count_dir)
        return sample

    def _estimate_velocity(self) -> np.ndarray:
        """Counts differentiated over the last ``velocity_window`` (fewer right after homing)."""
        w = min(self._steps, self._window)
        if w == 0:
            return np.zeros(3)
        size = len(self._history)
        dc = self._history[self._steps % size] - self._history[(self._steps - w) % size]
        return dc / (w * self.control_period * self._cpr)

    def _holding(self) -> np.ndarray:
        if self._command.mode == "velocity":
            return self._board.holding.copy()
        if self._latch is None:
            return _NOT_HOLDING  # read-only: one array for every period
        return self._latch.holding.copy()

    def _read(self) -> State:
        s = self._sample
        view = self._encoder_view
        if view is None:
            theta1 = self.home_theta1 + s.counts / self._cpr
            theta1_dot = self._estimate_velocity()
        else:
            theta1, theta1_dot = view[:3], view[3:]
        command = self._command
        if self._latch is None and command.mode == "pwm":
            holding = _NOT_HOLDING  # read-only: one array for every period
        else:
            holding = self._holding()
        return State._of({
            "time": s.time,
            "counts": s.counts,
            "theta1": theta1,
            "theta1_dot": theta1_dot,
            "command": command,
            "status": 0,
            "true_theta1": s.theta1,
            "true_theta1_dot": s.theta1_dot,
            "platform_xyz": s.platform_xyz,
            "extra": {
                "duty": s.duty,
                "current": s.current,
                "loop_misfit": s.loop_misfit,
                "platform_rotation": s.platform_rotation,
                "holding": holding,
            },
        })

    # -- simulator-only -------------------------------------------------------------------
    def apply_force(self, force, torque=None) -> None:
        """Apply an external force (3,) N (and torque (3,) N m) on the platform, at its origin
        p, in the base frame; it stays until changed (``apply_force(np.zeros(3))`` clears)."""
        self._require()
        self.plant.apply_force(force, torque)

    def set_pose(self, xyz) -> State:
        """Place the robot at rest at the analytic pose (IGM) of platform point ``xyz`` (3,) m;
        encoder counts are set to the counts of that pose relative to home."""
        self._require()
        self._sample = self.plant.set_pose(xyz)
        self._counts = self._sample.counts
        self._history[:] = self._counts
        self._encoder_view = None
        return self._read()

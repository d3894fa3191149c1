"""The board's control tick as the firmware runs it: velocity PID, velocity estimate, direction
latch, PWM rounding and the analogWrite duty.

The one home of "the board's velocity loop" in Python. It is ``Controller::poll`` /
``control_tick`` / ``drive`` of ``firmware/core/controller.cpp`` with ``ctl::Pid``
(``core/pid.cpp``) and ``enc::VelocityEstimator`` (``core/encoder.h``), vectorised over the
motors and computed in float32 operation by operation in the C++ order, so its outputs are the
firmware's bit for bit: ``tests/test_plant_board.py`` drives it and the firmware's core
compiled natively (``firmware/tests/board_loop.cpp``) with the same scripts and compares every
tick exactly (pwm, counting direction, held reversals, velocity estimate and integral).

What the firmware does each control tick (thesis 6.3, Fig 20: one PID per motor on the joint
velocity estimated from the counts):

- the tick runs when at least ``CONTROL_PERIOD_US`` (2 ms) have passed since the last one, with
  ``dt`` the time actually passed (``poll``);
- velocity estimate, counts/s: the counts differenced over a window of ``WINDOW`` (10) ticks,
  ``v = (c_k - c_{k-10}) * 1e6 / (t_k - t_{k-10})`` (fewer ticks right after ``begin``, the
  window then holding the counts at reset);
- PID in pwm units: ``u = kff r + kp e + ki sum(e dt) - kd dy/dt`` with ``e = r - y`` (the
  derivative on the measurement, zero on the first update after a reset), clamped to
  ``+-PWM_MAX``; while saturated the integral may only unwind (it keeps its value when the
  error pushes further into the limit);
- rounding to the nearest integer pwm, half away from zero;
- single-channel build: the direction latch (:class:`falcon_twin.encoder.DirectionLatch`, the
  firmware's ``enc::DirectionLatch``): a reversal waits at zero output until the motor has rested
  for ``rest_ms``, and the PID is reset on every tick a reversal is held; the latch's direction
  is the one the encoder interrupt counts with (:attr:`BoardVelocityLoop.count_dir`).
  Quadrature build: no latch, the output applies at once;
- the output stage, :func:`pwm_duty`: Arduino ``analogWrite`` of ``|pwm|`` (0 and 255 drive the
  pin, else fast PWM of duty ``(OCR + 1) / 256``) and the direction pin.

Not modelled here (they are the link's, not the loop's): the link watchdog, homing, telemetry.

Units are the firmware's: counts, counts/s, pwm in ``[-255, 255]``, integer microseconds.
Times are plain integers; the firmware's ``micros()`` wraps at 2^32 us and all its time
differences are modulo 2^32, which gives the same results while differences stay below
71 minutes.

Use in a simulator: call :meth:`BoardVelocityLoop.poll` at every physics step (or at least once
per control period) with the encoder counts; apply :meth:`BoardVelocityLoop.duty` to the motors
and count single-channel edges with :attr:`BoardVelocityLoop.count_dir`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from falcon_twin.encoder import DirectionLatch
from falcon_twin.protocol import (  # pwm_duty: the board's analogWrite stage
    CONTROL_PERIOD_US,
    DEFAULT_REST_MS,
    MAX_VELOCITY,
    MODE_IDLE,
    MODE_NAMES,
    MODE_PWM,
    MODE_VELOCITY,
    PWM_MAX,
    pwm_duty,
)

__all__ = ["BoardGains", "BoardVelocityLoop", "DEFAULT_GAINS", "WINDOW", "pwm_duty"]

_F = np.float32
WINDOW = 10  # ticks of the velocity estimate (enc::VelocityEstimator::WINDOW)
_LIMIT = _F(PWM_MAX)  # ctl::Pid's output limit
_US = _F(1e-6)  # the 1e-6f of dt = since * 1e-6f
_MEGA = _F(1e6)
_HALF = _F(0.5)
_ZERO = _F(0.0)


class BoardGains(NamedTuple):
    """Velocity-loop gains of one motor (``ctl::Gains``, the units of SET_GAINS): kp pwm per
    (count/s) of error, ki pwm per count of integrated error, kd pwm per (count/s^2) on the
    measurement, kff pwm per (count/s) of setpoint."""

    kp: float
    ki: float
    kd: float
    kff: float


# kDefaultGains of firmware/core/controller.cpp (the Falcon motor model of firmware/README.md)
DEFAULT_GAINS = BoardGains(0.01, 0.2, 0.0, 0.005)


def _round_pwm(u: np.ndarray) -> np.ndarray:
    """``round_pwm`` of controller.cpp: ``(int16_t)(u >= 0 ? u + 0.5f : u - 0.5f)``."""
    return np.trunc(np.where(u >= _ZERO, u + _HALF, u - _HALF)).astype(np.int16)


class BoardVelocityLoop:
    """The firmware's control tick for ``n`` motors (see the module docstring).

    Parameters
    ----------
    n : number of motors.
    encoder : the firmware build, ``"single"`` (direction latch) or ``"quadrature"`` (none).
    gains : :class:`BoardGains` for every motor (default the firmware's ``kDefaultGains``).
    rest_ms : the latch's rest time, ms (SET_CONFIG's ``rest``; default the firmware's).

    Notes
    -----
    State after each call, arrays of shape ``(n,)``: :attr:`output` (int16 pwm given to the
    motor), :attr:`count_dir` (int8, +1/-1), :attr:`holding` (bool, a reversal waits),
    :attr:`velocity` (float32 counts/s), :attr:`integral` (float32 pwm), :attr:`setpoint`
    (float32 counts/s); :attr:`mode`.
    """

    def __init__(self, n: int = 3, *, encoder: str = "single", gains=DEFAULT_GAINS,
                 rest_ms: int = DEFAULT_REST_MS) -> None:
        if encoder not in ("single", "quadrature"):
            raise ValueError(f"encoder must be 'single' or 'quadrature', got {encoder!r}")
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise ValueError(f"n must be a positive integer, got {n!r}")
        self.n = int(n)
        self.encoder = encoder
        self._kp = np.zeros(self.n, _F)
        self._ki = np.zeros(self.n, _F)
        self._kd = np.zeros(self.n, _F)
        self._kff = np.zeros(self.n, _F)
        self.set_rest_ms(rest_ms)
        self.set_gains(gains)
        self._latch = DirectionLatch(self.n, 0.0) if encoder == "single" else None
        self.begin(0, np.zeros(self.n, np.int64))

    # -- configuration (SET_GAINS, SET_CONFIG) ---------------------------------------------
    def set_gains(self, gains, mask: int | None = None) -> None:
        """SET_GAINS: ``gains`` (a :class:`BoardGains` or ``(kp, ki, kd, kff)``) for the motors
        whose bit is set in ``mask`` (default all), whose PIDs are then reset."""
        g = BoardGains(*(float(x) for x in gains))
        for name, value in g._asdict().items():
            if not 0.0 <= value <= 1e4:  # NaN fails too
                raise ValueError(f"gain {name} must be within [0, 1e4], got {value!r}")
        sel = self._mask(mask)
        self._kp[sel], self._ki[sel], self._kd[sel], self._kff[sel] = g
        if hasattr(self, "_integ"):
            self._reset_pid(sel)

    def set_rest_ms(self, rest_ms: int) -> None:
        """SET_CONFIG's rest time, ms in [0, 1000] (0: a reversal waits one tick at zero)."""
        if not (isinstance(rest_ms, int | np.integer) and 0 <= rest_ms <= 1000):
            raise ValueError(f"rest_ms must be an integer within [0, 1000], got {rest_ms!r}")
        self.rest_us = int(rest_ms) * 1000

    def gains(self, motor: int) -> BoardGains:
        """The gains of ``motor`` as the board holds them (float32 values)."""
        return BoardGains(float(self._kp[motor]), float(self._ki[motor]),
                          float(self._kd[motor]), float(self._kff[motor]))

    # -- lifecycle and modes ---------------------------------------------------------------
    def begin(self, now_us: int, counts) -> None:
        """After a reset (``Controller::begin``): idle, outputs zero, the estimate's window
        and the latch's timers filled with ``counts`` ``(n,)`` at ``now_us``."""
        counts = self._counts(counts)
        self.mode = MODE_IDLE
        self.output = np.zeros(self.n, np.int16)
        self.setpoint = np.zeros(self.n, _F)
        self.pwm_command = np.zeros(self.n, np.int16)
        self.velocity = np.zeros(self.n, _F)
        self._c = np.tile(counts, (WINDOW, 1))
        self._t = np.full((WINDOW, self.n), int(now_us), np.int64)
        self._head = 0
        self._integ = np.zeros(self.n, _F)
        self._prev = np.zeros(self.n, _F)
        self._first = np.ones(self.n, bool)
        self._last_tick_us = int(now_us)
        if self._latch is not None:
            self._latch.reset(counts, float(now_us))
        self.count_dir = self._dir()
        self.holding = np.zeros(self.n, bool)

    def set_mode(self, mode: int, now_us: int) -> None:
        """SET_MODE (``enter_mode``): setpoints and pwm commands zero, PIDs reset; idle also
        stops the motors at once (not through the latch, as ``stop_all``)."""
        if mode not in (MODE_IDLE, MODE_PWM, MODE_VELOCITY):
            raise ValueError(f"mode must be idle, pwm or velocity ({MODE_IDLE}, {MODE_PWM}, "
                             f"{MODE_VELOCITY}), got {mode!r}")
        self.mode = int(mode)
        self.setpoint[:] = 0.0
        self.pwm_command[:] = 0
        self._reset_pid(np.ones(self.n, bool))
        if mode == MODE_IDLE:
            self.output[:] = 0

    def set_velocity(self, counts_per_s) -> None:
        """SET_VELOCITY: setpoints ``(n,)`` counts/s (float32 on the board); velocity mode only."""
        if self.mode != MODE_VELOCITY:
            raise ValueError(f"a velocity setpoint needs velocity mode, the board is in "
                             f"{MODE_NAMES[self.mode]} mode")
        v = np.broadcast_to(np.asarray(counts_per_s, dtype=float), (self.n,))
        if not np.all(np.abs(v) <= MAX_VELOCITY):  # NaN fails too
            raise ValueError(f"velocity setpoints must be finite and within +-{MAX_VELOCITY:g} "
                             f"counts/s, got {v.tolist()}")
        self.setpoint = v.astype(_F)

    def set_pwm(self, pwm, counts, now_us: int) -> np.ndarray:
        """SET_PWM: integer pwm ``(n,)`` in ``[-255, 255]``, pwm mode only; applied at once
        through the latch (as the firmware does), with the current ``counts``. Returns the
        output."""
        if self.mode != MODE_PWM:
            raise ValueError(f"a pwm setpoint needs pwm mode, the board is in "
                             f"{MODE_NAMES[self.mode]} mode")
        p = np.broadcast_to(np.asarray(pwm), (self.n,))
        if not (np.all(p == np.round(p)) and np.all(np.abs(p) <= PWM_MAX)):
            raise ValueError(f"pwm must be integers within +-{PWM_MAX}, got {p.tolist()}")
        self.pwm_command = p.astype(np.int16)
        self._drive(self.pwm_command, self._counts(counts), int(now_us))
        return self.output.copy()

    # -- the loop --------------------------------------------------------------------------
    def poll(self, now_us: int, counts) -> bool:
        """``Controller::poll``'s control part: runs :meth:`tick` when ``CONTROL_PERIOD_US``
        or more have passed since the last tick, with ``dt`` the time passed. Returns whether
        it ticked."""
        since = int(now_us) - self._last_tick_us
        if since < CONTROL_PERIOD_US:
            return False
        self._last_tick_us = int(now_us)
        self.tick(now_us, counts, _F(since) * _US)
        return True

    def tick(self, now_us: int, counts, dt) -> np.ndarray:
        """One control tick at ``now_us`` with encoder ``counts`` ``(n,)`` and ``dt`` seconds
        (float32 on the board) since the previous tick. Returns the output pwm ``(n,)``."""
        counts = self._counts(counts)
        now_us = int(now_us)
        dt = _F(dt)
        v = self._estimate(counts, now_us)
        if self.mode == MODE_VELOCITY:
            wanted = _round_pwm(self._pid(self.setpoint, v, dt))
        elif self.mode == MODE_PWM:
            wanted = self.pwm_command.copy()
        else:
            wanted = np.zeros(self.n, np.int16)
        self._drive(wanted, counts, now_us)
        return self.output.copy()

    def duty(self) -> np.ndarray:
        """The signed duty ``(n,)`` on the motors now (:func:`pwm_duty` of :attr:`output`)."""
        return pwm_duty(self.output)

    @property
    def integral(self) -> np.ndarray:
        """The PIDs' integral terms ``(n,)``, pwm (float32)."""
        return self._integ.copy()

    # -- internals -------------------------------------------------------------------------
    def _estimate(self, counts: np.ndarray, now_us: int) -> np.ndarray:
        """enc::VelocityEstimator::update: replaces the oldest sample with the newest."""
        h = self._head
        dc = counts - self._c[h]
        dt = now_us - self._t[h]
        self._c[h] = counts
        self._t[h] = now_us
        self._head = (h + 1) % WINDOW
        with np.errstate(divide="ignore", invalid="ignore"):
            v = dc.astype(_F) * _MEGA / dt.astype(_F)  # (float)dc * 1e6f / (float)dt
        self.velocity = np.where(dt != 0, v, _ZERO).astype(_F)
        return self.velocity

    def _pid(self, r: np.ndarray, y: np.ndarray, dt: np.float32) -> np.ndarray:
        """ctl::Pid::update, float32 in the C++ order of operations."""
        e = r - y
        use_d = (self._kd != _ZERO) & ~self._first & (dt > _ZERO)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(use_d, (y - self._prev) / dt, _ZERO).astype(_F)
        self._prev = y.copy()
        self._first[:] = False
        base = self._kff * r + self._kp * e - self._kd * d
        integ = self._integ + self._ki * e * dt
        u = base + integ
        high = u > _LIMIT
        low = u < -_LIMIT
        keep = (high & ~(e < _ZERO)) | (low & ~(e > _ZERO))  # anti-windup: only unwinding
        self._integ = np.where(keep, self._integ, integ).astype(_F)
        return np.where(high, _LIMIT, np.where(low, -_LIMIT, u)).astype(_F)

    def _drive(self, wanted: np.ndarray, counts: np.ndarray, now_us: int) -> None:
        """Controller::drive: through the latch on the single build, PID reset while held."""
        if self._latch is None:
            out = wanted.astype(np.int16)
        else:
            self._latch.rest_time = float(self.rest_us)  # the latch runs in microseconds here
            out = self._latch.apply(wanted, counts, float(now_us)).astype(np.int16)
            self._reset_pid(self._latch.holding)
            self.holding = self._latch.holding.copy()
            self.count_dir = self._dir()
        self.output = out

    def _reset_pid(self, sel: np.ndarray) -> None:
        self._integ[sel] = 0.0
        self._prev[sel] = 0.0
        self._first[sel] = True

    def _dir(self) -> np.ndarray:
        if self._latch is None:
            return np.ones(self.n, np.int8)
        return self._latch.dir.astype(np.int8)

    def _mask(self, mask: int | None) -> np.ndarray:
        if mask is None:
            return np.ones(self.n, bool)
        if not (isinstance(mask, int | np.integer) and 0 < mask < (1 << self.n)):
            raise ValueError(f"mask must select motors 0..{self.n - 1} (1..{(1 << self.n) - 1}), "
                             f"got {mask!r}")
        return (int(mask) >> np.arange(self.n)) & 1 == 1

    def _counts(self, counts) -> np.ndarray:
        c = np.asarray(counts)
        if c.shape != (self.n,) or not np.issubdtype(c.dtype, np.integer):
            raise ValueError(f"counts must be {self.n} integers, got {counts!r}")
        return c.astype(np.int64)

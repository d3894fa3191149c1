"""The one interface every controller uses, for the simulator and the hardware alike.

A controller sees only :class:`Backend`: it reads a :class:`State`, writes a :class:`Command`
and calls :meth:`Backend.step` once per control period. Whether MuJoCo or the Arduino over a
serial link sits behind it is invisible to the controller.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from falcon_twin.params import FalconParams

__all__ = ["Backend", "Command", "State", "CommandMode", "BackendError", "NotConnectedError"]

CommandMode = Literal["pwm", "velocity"]


class BackendError(RuntimeError):
    """A backend failed (lost link, fault reported by the device, physics blew up)."""


class NotConnectedError(ConnectionError):
    """The backend was used before ``open``/``home`` or after ``close``."""


@dataclass(frozen=True)
class State:
    """What a controller may know at one instant; arrays are ``(3,)``, one entry per leg.

    ``theta1`` and ``theta1_dot`` are derived from the encoder counts only (radians at the
    joint, rad/s), as the hardware sees them. The ``true_*`` fields and ``platform_xyz`` are
    ground truth, present only on a simulator (None on hardware).
    """

    time: float  # s, backend clock (simulation time or firmware timestamp)
    counts: np.ndarray  # int, raw encoder counts per motor since homing
    theta1: np.ndarray  # rad, actuated angles from counts (thesis theta1)
    theta1_dot: np.ndarray  # rad/s, joint velocity estimate from counts
    command: Command | None = None  # the command in force (after clipping)
    status: int = 0  # fault / status bits (0 = all fine); see the backend's docs
    true_theta1: np.ndarray | None = None  # rad, simulator ground truth
    true_theta1_dot: np.ndarray | None = None  # rad/s, simulator ground truth
    platform_xyz: np.ndarray | None = None  # m, simulator ground truth, base frame
    extra: dict = field(default_factory=dict)  # backend-specific telemetry (counters, ...)

    @classmethod
    def _of(cls, fields: dict | None = None, /, **kwargs) -> State:
        """``State(**fields)`` with every field given, for a backend's per-period read: the
        same object without the frozen dataclass's field-by-field ``object.__setattr__``
        (two thirds of the cost of building it, about 1 us a control period). The fields as
        one dict (a literal: cheaper than keywords) or as keywords."""
        if fields is None:
            fields = kwargs
        if len(fields) != _STATE_FIELDS:
            raise TypeError(f"State._of needs all {_STATE_FIELDS} fields, got {sorted(fields)}")
        state = object.__new__(cls)
        state.__dict__.update(fields)
        return state


_STATE_FIELDS = len(State.__dataclass_fields__)


@dataclass(frozen=True)
class Command:
    """A per-motor command: PWM duty in [-1, 1], or joint-velocity setpoints in rad/s for an
    on-board velocity loop."""

    mode: CommandMode
    value: np.ndarray  # (3,)

    def __post_init__(self) -> None:
        if self.mode not in ("pwm", "velocity"):
            raise ValueError(f"command mode must be 'pwm' or 'velocity', got {self.mode!r}")
        value = np.asarray(self.value, dtype=float)
        if value.shape != (3,):
            raise ValueError(f"command value must have shape (3,), got {value.shape}")
        if not all(map(math.isfinite, value.tolist())):  # 10x faster than np.isfinite on (3,)
            raise ValueError(f"command value must be finite, got {value.tolist()}")
        object.__setattr__(self, "value", value)

    @classmethod
    def pwm(cls, duty) -> Command:
        return cls("pwm", duty)

    @classmethod
    def _of(cls, mode: CommandMode, value: np.ndarray) -> Command:
        """``Command(mode, value)`` without the checks, for a controller's fast path whose
        ``value`` is already a finite float ``(3,)`` array (a compiled kernel checked it) that
        nothing changes afterwards: the same object at a sixth of the cost (about 1 us a
        control period)."""
        command = object.__new__(cls)
        command.__dict__.update(mode=mode, value=value)
        return command

    @classmethod
    def velocity(cls, rad_per_s) -> Command:
        return cls("velocity", rad_per_s)

    def clipped(self, limit: float) -> Command:
        return Command(self.mode, np.minimum(np.maximum(self.value, -limit), limit))


class Backend(abc.ABC):
    """Base class of every backend; a context manager (``with SimBackend(p) as robot:``).

    Subclasses implement ``_open``, ``_home``, ``_read``, ``_write``, ``_step`` and
    ``_close``; the public methods add the not-connected check.
    """

    #: seconds between two :meth:`step` calls
    control_period: float
    params: FalconParams

    def __init__(self, params: FalconParams, control_period: float) -> None:
        if not control_period > 0:
            raise ValueError(f"control_period must be positive, got {control_period!r}")
        self.params = params
        self.control_period = float(control_period)
        self._connected = False

    # -- lifecycle ----------------------------------------------------------------------
    def open(self) -> Backend:
        if not self._connected:
            self._open()
            self._connected = True
        return self

    def close(self) -> None:
        """Stop the motors and release the resources; safe to call twice."""
        if self._connected:
            try:
                self._close()
            finally:
                self._connected = False

    def __enter__(self) -> Backend:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return self._connected

    def _require(self) -> None:
        if not self._connected:
            raise NotConnectedError(f"{type(self).__name__} is not open: call open() or use 'with'")

    # -- the control interface ------------------------------------------------------------
    def home(self) -> State:
        """Bring the robot to its reference pose and zero the encoders; returns the state."""
        self._require()
        return self._home()

    def read(self) -> State:
        """The latest state, without advancing time."""
        self._require()
        return self._read()

    # write and step run every control period: the connected check is inlined there
    def write(self, command: Command) -> Command:
        """Set the command for the next periods; returns the command actually applied after
        the backend's own clipping."""
        if not self._connected:
            self._require()
        if not isinstance(command, Command):
            raise TypeError(f"write() takes a Command, got {type(command).__name__}")
        return self._write(command)

    def step(self) -> State:
        """Advance one control period (simulate it, or wait for the next telemetry)."""
        if not self._connected:
            self._require()
        return self._step()

    # -- subclass hooks -----------------------------------------------------------------
    @abc.abstractmethod
    def _open(self) -> None: ...

    @abc.abstractmethod
    def _home(self) -> State: ...

    @abc.abstractmethod
    def _read(self) -> State: ...

    @abc.abstractmethod
    def _write(self, command: Command) -> Command: ...

    @abc.abstractmethod
    def _step(self) -> State: ...

    @abc.abstractmethod
    def _close(self) -> None: ...

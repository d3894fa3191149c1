"""Cartesian reference trajectories: position and velocity of the platform point, metres.

Each trajectory is a callable ``traj(t) -> (x, x_dot)`` with ``t`` a scalar or an array
``(n,)`` and ``x, x_dot`` of shape ``(3,)`` or ``(n, 3)`` (m, m/s), plus a ``duration``
(``inf`` when it runs forever).

:func:`thesis_ellipse` is the reference of thesis 6.2 / Fig 19,
``X* = 40 cos(0.5 t), Y* = 40 sin(0.5 t), Z* = 0.05 sin(0.5 t)`` mm about the workspace centre.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field

import numpy as np

from falcon_twin import workspace
from falcon_twin.params import FalconParams

__all__ = [
    "Trajectory",
    "Dwell",
    "Ellipse",
    "MinimumJerk",
    "Sequence",
    "thesis_ellipse",
    "with_lead_in",
    "PeriodTable",
]


class Trajectory(abc.ABC):
    """Base class: subclasses implement :meth:`_eval` over a 1-D array of times."""

    duration: float = math.inf

    def __call__(self, t):
        arr = np.asarray(t, dtype=float)
        if not np.isfinite(arr).all():
            raise ValueError(f"t must be finite, got {t!r}")
        x, v = self._eval(arr.reshape(-1))
        if arr.ndim == 0:
            return x[0], v[0]
        return x, v

    @abc.abstractmethod
    def _eval(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities ``(n, 3)`` at times ``t`` ``(n,)``."""

    def bind_start(self, xyz) -> Trajectory:
        """This trajectory with an open start (see :func:`with_lead_in`) bound to ``xyz``;
        controllers call it at reset with the measured position. Default: unchanged."""
        return self


def _point(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be a finite point of shape (3,), got {value!r}")
    return v


@dataclass(frozen=True)
class Dwell(Trajectory):
    """Stay at ``point`` (m) for ``duration`` s (a constant reference; the guidance force law
    that locks at a target is :class:`falcon_twin.guidance.fixtures.HoldAtTarget`)."""

    point: np.ndarray
    duration: float = math.inf

    def __post_init__(self):
        object.__setattr__(self, "point", _point("point", self.point))

    def _eval(self, t):
        return np.tile(self.point, (len(t), 1)), np.zeros((len(t), 3))


@dataclass(frozen=True)
class Ellipse(Trajectory):
    """``x = c + (ax cos(w t + ph), ay sin(w t + ph), az sin(w t + ph))`` (thesis 6.2).

    ``center`` m, semi-axes ``ax, ay, az`` m, angular rate ``omega`` rad/s, phase ``phase``
    rad; ``duration`` defaults to ``periods`` full turns."""

    center: np.ndarray
    ax: float = 0.040
    ay: float = 0.040
    az: float = 0.05e-3
    omega: float = 0.5
    phase: float = 0.0
    periods: float = 1.0
    duration: float = field(default=math.nan)

    def __post_init__(self):
        object.__setattr__(self, "center", _point("center", self.center))
        for name in ("ax", "ay", "az", "omega", "phase", "periods"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not self.omega > 0:
            raise ValueError(f"omega must be positive, got {self.omega!r}")
        if not self.periods > 0:
            raise ValueError(f"periods must be positive, got {self.periods!r}")
        if math.isnan(self.duration):
            object.__setattr__(self, "duration", self.periods * 2 * math.pi / self.omega)

    @property
    def period(self) -> float:
        return 2 * math.pi / self.omega

    def _eval(self, t):
        a = self.omega * t + self.phase
        c, s = np.cos(a), np.sin(a)
        x = self.center + np.stack([self.ax * c, self.ay * s, self.az * s], axis=-1)  # 6.2
        v = self.omega * np.stack([-self.ax * s, self.ay * c, self.az * c], axis=-1)
        return x, v


@dataclass(frozen=True)
class MinimumJerk(Trajectory):
    """Rest-to-rest minimum-jerk move from ``start`` to ``end`` (m) in ``duration`` s, then
    holding ``end``: ``x = x0 + (x1 - x0)(10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / T``.
    ``start=None`` leaves the start open until :meth:`bind_start`."""

    start: np.ndarray | None
    end: np.ndarray
    duration: float = 1.0

    def __post_init__(self):
        if self.start is not None:
            object.__setattr__(self, "start", _point("start", self.start))
        object.__setattr__(self, "end", _point("end", self.end))
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be positive and finite, got {self.duration!r}")

    def bind_start(self, xyz) -> MinimumJerk:
        if self.start is not None:
            return self
        return MinimumJerk(np.asarray(xyz, dtype=float), self.end, self.duration)

    def _eval(self, t):
        if self.start is None:
            raise ValueError("this minimum-jerk move has an open start: call bind_start(xyz)")
        s = np.clip(t / self.duration, 0.0, 1.0)[:, None]
        shape = 10 * s**3 - 15 * s**4 + 6 * s**5
        rate = (30 * s**2 - 60 * s**3 + 30 * s**4) / self.duration
        d = self.end - self.start
        return self.start + d * shape, d * rate


@dataclass(frozen=True)
class Sequence(Trajectory):
    """Trajectories one after the other, each for its ``duration`` (the last may be
    infinite); ``t`` of each piece restarts at 0."""

    pieces: tuple

    def __post_init__(self):
        if not self.pieces:
            raise ValueError("pieces must hold at least one trajectory")
        for i, p in enumerate(self.pieces[:-1]):
            if not math.isfinite(p.duration):
                raise ValueError(f"piece {i} has an infinite duration but is not the last")
        object.__setattr__(self, "pieces", tuple(self.pieces))
        object.__setattr__(self, "_starts", np.concatenate(
            [[0.0], np.cumsum([p.duration for p in self.pieces[:-1]])]))

    @property
    def starts(self) -> np.ndarray:
        return self._starts.copy()

    def bind_start(self, xyz) -> Sequence:
        return Sequence((self.pieces[0].bind_start(xyz), *self.pieces[1:]))

    @property
    def duration(self) -> float:  # type: ignore[override]
        return float(sum(p.duration for p in self.pieces))

    def _eval(self, t):
        starts = self._starts
        if len(t) == 1:  # the control loop's case: one time, one piece
            i = max(0, min(int(np.searchsorted(starts, t[0], side="right")) - 1,
                           len(self.pieces) - 1))
            return self.pieces[i]._eval(t - starts[i])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        x = np.empty((len(t), 3))
        v = np.empty((len(t), 3))
        for i, piece in enumerate(self.pieces):
            sel = idx == i
            if np.any(sel):
                x[sel], v[sel] = piece._eval(t[sel] - starts[i])
        return x, v


def with_lead_in(traj: Trajectory, start=None, duration: float = 2.0) -> Sequence:
    """``traj`` preceded by a minimum-jerk move from ``start`` to ``traj(0)`` (m); with
    ``start=None`` the move starts wherever the robot is when the controller resets (on
    hardware the homed pose is not the workspace centre)."""
    x0, _ = traj(0.0)
    start = None if start is None else np.asarray(start, dtype=float)
    return Sequence((MinimumJerk(start, x0, duration), traj))


def thesis_ellipse(params: FalconParams, *, periods: float = 1.0, **changes) -> Ellipse:
    """The Fig 19 reference about ``workspace.home_position(params)``: semi-axes 40 mm, 40 mm
    and 0.05 mm, 0.5 rad/s (thesis 6.2); ``changes`` override any :class:`Ellipse` field."""
    center = changes.pop("center", None)
    if center is None:  # not as pop's default: home_position costs milliseconds
        center = workspace.home_position(params)
    return Ellipse(center=center, periods=periods, **changes)


def _boundaries(traj: Trajectory, offset: float = 0.0) -> list[float] | None:
    """Times where ``traj`` may jump (its pieces' starts), or None for a trajectory type this
    module does not know (then it is evaluated every time)."""
    if isinstance(traj, Sequence):
        out = []
        for start, piece in zip(traj._starts, traj.pieces, strict=True):
            inner = _boundaries(piece, offset + float(start))
            if inner is None:
                return None
            out += [offset + float(start), *inner]
        return out
    if type(traj) in (Dwell, Ellipse, MinimumJerk):
        return []
    return None


class PeriodTable:
    """``traj(t)`` at the control periods ``t = k dt``, evaluated a block of periods at a time
    (one vectorised call instead of one call per period: the control loop's fast path).

    ``lookup(t)`` returns ``(x (3,), v (3,), k)`` with the row of the period ``k`` that ``t``
    falls on (within ``1e-6 dt``), or None when ``t`` is off the grid, near a piece boundary of
    a :class:`Sequence` (where the plain call picks the piece by the exact ``t``), or ``traj``
    is of a type whose jumps are unknown: the caller then calls ``traj(t)`` itself. The values
    differ from ``traj(t)`` only by the trajectory's change over ``|t - k dt|``.
    ``flag(x)`` (optional, ``(n, 3) -> (n,)`` bool) is evaluated on each block too, for example
    a fixture's ``contains``; ``lookup`` then also gives ``flags[k]`` as ``table.flag_of(k)``.
    """

    def __init__(self, traj: Trajectory, dt: float, *, block: int = 4096, flag=None) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        self.traj = traj
        self.dt = float(dt)
        self.block = int(block)
        self.flag = flag
        self.tol = 1e-6 * self.dt
        bounds = _boundaries(traj)
        self.enabled = bounds is not None
        self._bounds = np.asarray(bounds or [], dtype=float)
        self._x = np.empty((0, 3))
        self._v = np.empty((0, 3))
        self._flags = np.empty(0, dtype=bool)
        self._near = np.empty(0, dtype=bool)
        #: ``(n,)`` the rows ``lookup`` returns as they are (off a boundary, and flagged when
        #: there is a ``flag``): what a compiled caller may read without asking
        self.ok = np.empty(0, dtype=bool)

    def _extend(self, k: int) -> None:
        n0 = len(self._x)
        n1 = max(n0 + self.block, k + 1)
        t = np.arange(n0, n1) * self.dt
        x, v = self.traj(t)
        near = np.zeros(len(t), dtype=bool)
        for b in self._bounds:
            near |= np.abs(t - b) <= 2 * self.tol
        self._x = np.concatenate([self._x, x])
        self._v = np.concatenate([self._v, v])
        self._near = np.concatenate([self._near, near])
        if self.flag is not None:
            self._flags = np.concatenate([self._flags, np.asarray(self.flag(x), dtype=bool)])
        self.ok = ~self._near & (self._flags if self.flag is not None else True)
        if not self.enabled:
            self.ok[:] = False

    def lookup(self, t: float):
        if not self.enabled or not t >= 0:
            return None
        k = int(round(t / self.dt))
        if abs(t - k * self.dt) > self.tol:
            return None
        if k >= len(self._x):
            self._extend(k)
        if self._near[k]:
            return None
        return self._x[k], self._v[k], k

    def flag_of(self, k: int) -> bool:
        return bool(self._flags[k])

    @property
    def rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The table so far: positions and velocities ``(n, 3)``."""
        if not len(self._x):
            self._extend(0)
        return self._x, self._v

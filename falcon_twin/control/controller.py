"""What every controller shares, and the loop that runs one on a :class:`Backend`.

A controller turns the :class:`~falcon_twin.backends.base.State` of one control period into a
:class:`~falcon_twin.backends.base.Command`; it sees nothing but the Backend interface
(``read``/``write``/``step``), so the same object drives the simulator and the hardware.
:func:`run` is that loop; it records what a person needs to judge the run.
"""

from __future__ import annotations

import abc
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from falcon_twin import kinematics
from falcon_twin.backends.base import Backend, Command, State
from falcon_twin.params import FalconParams
from falcon_twin.pointkin import PointKinematics

__all__ = ["Controller", "PlatformEstimator", "RunData", "TelemetryLog", "run"]


class PlatformEstimator:
    """Platform position and Jacobian from measured angles by forward geometry (ERRATA,
    forward geometry), warm-started with the previous solution.

    The fast scalar Newton of :class:`~falcon_twin.pointkin.PointKinematics` runs
    first; if it fails the batch :func:`falcon_twin.kinematics.forward` retries from the
    previous solution. When both fail the last good position is kept and ``ok`` is False.
    ``xyz`` (3,) and ``jacobian`` (3, 3) are updated in place (the compiled
    :func:`falcon_twin.control.kernels.track` of :meth:`update_fast` writes the same arrays).
    """

    def __init__(self, params: FalconParams, guess=None) -> None:
        self.params = params
        self.kin = PointKinematics(params)
        self.xyz = np.array(
            kinematics.default_guess(params) if guess is None else guess, dtype=float)
        self.jacobian = np.array(kinematics.jacobian(params, xyz=self.xyz), dtype=float)
        self.ok = True
        self._K = None

    def update(self, theta1) -> np.ndarray:
        res = self.kin.track(theta1, self.xyz)
        if res is None:
            res = self._retry(theta1)
        self.ok = res is not None
        if self.ok:
            self.xyz[:], self.jacobian[:] = res
        return self.xyz.copy()

    def _retry(self, theta1):
        fk = kinematics.forward(self.params, theta1, self.xyz, max_iter=20)
        if bool(fk.converged):
            return fk.xyz, kinematics.jacobian(self.params, xyz=fk.xyz)
        return None

    def update_fast(self, theta1: np.ndarray, *, retry_only: bool = False) -> bool:
        """:meth:`update` through the compiled Newton (``theta1`` a float (3,) array); the
        batch retry stays plain (``retry_only``: the compiled Newton already failed). Returns
        ``ok``; ``xyz`` and ``jacobian`` hold the result."""
        if self._K is None:
            from falcon_twin.control import kernels

            self._K = kernels.pack_kinematics(self.params)
            self._track = kernels.track
        if not retry_only and self._track(self._K, theta1, self.xyz, self.jacobian, 1e-12, 8):
            self.ok = True
            return True
        res = self._retry(theta1)
        self.ok = res is not None
        if self.ok:
            self.xyz[:], self.jacobian[:] = res
        return self.ok


class TelemetryLog:
    """The telemetry of every update of a run in one preallocated float table, one row per
    update (the fast paths write their row in place, so :func:`run` copies nothing per period).

    ``layout`` maps each telemetry key to its columns ``(start, stop)``; ``scratch`` columns
    follow them (kernel outputs that are not telemetry). :meth:`new_row` hands out a fresh
    row (never written again, so :meth:`last`'s arrays stay valid after later updates).
    """

    def __init__(self, layout: dict[str, tuple[int, int]], scratch: int = 0,
                 capacity: int = 4096) -> None:
        self.layout = dict(layout)
        self.width = max(stop for _, stop in self.layout.values()) + int(scratch)
        self._table = np.zeros((max(1, int(capacity)), self.width))
        self.n = 0
        self._last: dict | None = None

    def reset(self) -> None:
        self.n = 0
        self._last = None

    def new_row(self) -> np.ndarray:
        if self.n == len(self._table):
            self._table = np.concatenate([self._table, np.zeros_like(self._table)])
        row = self._table[self.n]
        self.n += 1
        self._last = None
        return row

    def repeat(self) -> None:
        """A row equal to the previous one (an update that left the telemetry unchanged)."""
        prev = self._table[self.n - 1] if self.n else None
        row = self.new_row()
        if prev is not None:
            row[:] = prev

    def last(self) -> dict[str, np.ndarray]:
        """The last row as the ``telemetry`` dict (views into it)."""
        if self._last is None:
            if not self.n:
                return {}
            row = self._table[self.n - 1]
            self._last = {k: row[a:b] for k, (a, b) in self.layout.items()}
        return self._last

    def arrays(self) -> dict[str, np.ndarray]:
        """Every row since :meth:`reset`: key -> ``(n, width)`` array (copies)."""
        t = self._table[:self.n]
        return {k: t[:, a:b].copy() for k, (a, b) in self.layout.items()}


class Controller(abc.ABC):
    """Base class: :meth:`reset` at the start of a run, :meth:`update` once per period.

    ``telemetry`` holds the arrays of the last update that :func:`run` records (for example
    the reference and the estimated platform position); keys must stay the same all run.
    """

    params: FalconParams
    dt: float

    def __init__(self) -> None:
        self.telemetry: dict[str, np.ndarray] = {}

    @property
    def stopped(self) -> bool:
        """True once the controller's safety layer latched its emergency stop."""
        safety = getattr(self, "safety", None)
        return bool(safety is not None and safety.estopped)

    def telemetry_log(self) -> dict[str, np.ndarray] | None:
        """The telemetry of every update since :meth:`reset` as ``(n, ...)`` arrays, when the
        controller keeps it itself (a fast path's :class:`TelemetryLog`); None otherwise, and
        :func:`run` records ``telemetry`` each period."""
        return None

    @abc.abstractmethod
    def reset(self, state: State) -> None: ...

    @abc.abstractmethod
    def update(self, state: State) -> Command: ...


@dataclass
class RunData:
    """Arrays of one run, one row per control period (SI units)."""

    params: FalconParams
    data: dict[str, np.ndarray] = field(default_factory=dict)
    wall_time: float = 0.0
    stopped_at: float | None = None  # s, backend time of an emergency stop that ended the run

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        np.savez_compressed(path, **self.data)
        return path


def run(
    backend: Backend,
    controller: Controller,
    duration: float,
    *,
    home: bool = True,
    progress: bool = False,
    log_path=None,
    log_meta: dict | None = None,
    stop_on_estop: bool = True,
    on_period=None,
) -> RunData:
    """Run ``controller`` on an open ``backend`` for ``duration`` seconds of backend time.

    Records per period: ``time``, ``counts``, ``theta1``, ``duty`` (what the controller asked),
    ``applied`` (what the backend applied), every key of ``controller.telemetry``, and on a
    simulator the ground truth ``true_theta1``, ``true_theta1_dot``, ``platform_xyz``.
    With ``log_path`` every period is also written to a run log in the format shared by all
    backends (:class:`falcon_twin.logs.RunLogWriter`, CSV), with the controller's ``x_ref``
    and ``x_est`` telemetry as reference and estimate and ``log_meta`` in its metadata.
    With ``stop_on_estop`` the run ends at the period where the controller's safety layer
    latched its emergency stop (``RunData.stopped_at`` is then that time).
    ``on_period(state, telemetry)`` is called once per period after it is recorded (the
    live view, :class:`falcon_twin.replay.live.LiveView`); it must not change either.
    The motors are stopped (zero duty) when the run ends or fails.
    """
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration!r}")
    state = backend.home() if home else backend.read()
    controller.reset(state)
    n = int(round(duration / backend.control_period))
    rec = _Recorder(n)
    steps = range(n)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=type(controller).__name__, unit="step")
    writer = None
    stopped_at = None
    if log_path is not None:
        from falcon_twin.logs import RunLogWriter

        writer = RunLogWriter(log_path, backend.params, backend=type(backend).__name__,
                              controller=type(controller).__name__, **(log_meta or {}))
    own_log = controller.telemetry_log() is not None  # the controller keeps its telemetry
    truth = state.true_theta1 is not None
    xyz = state.platform_xyz is not None
    start = _time.perf_counter()
    try:
        for k in steps:
            cmd = controller.update(state)
            if writer is not None:
                tel = controller.telemetry
                writer.record(state, reference=tel.get("x_ref"),
                              xyz_estimate=tel.get("x_est"))
            applied = backend.write(cmd)
            rec.row(k, state, cmd, applied, truth, xyz)
            if not own_log:
                rec.telemetry(k, controller.telemetry)
            if on_period is not None:
                on_period(state, controller.telemetry)
            if stop_on_estop and controller.stopped:
                stopped_at = state.time
                break
            state = backend.step()
    finally:
        backend.write(Command.pwm(np.zeros(3)))
        if writer is not None:
            writer.close()
    data = rec.arrays()
    if own_log:
        data.update(controller.telemetry_log())
    log = RunData(backend.params, data)
    log.wall_time = _time.perf_counter() - start
    log.stopped_at = stopped_at
    return log


class _Recorder:
    """The per-period records of :func:`run`: references to each period's arrays (the backend
    hands out fresh ones), stacked once at the end."""

    def __init__(self, n: int) -> None:
        self.lists: dict[str, list] = {}
        self._state = None

    def row(self, k: int, state: State, cmd: Command, applied: Command, truth: bool,
            xyz: bool) -> None:
        if self._state is None:
            keys = ["time", "counts", "theta1", "duty", "applied"]
            keys += ["true_theta1", "true_theta1_dot"] if truth else []
            keys += ["platform_xyz"] if xyz else []
            self._state = [self.lists.setdefault(key, []).append for key in keys]
            self._truth, self._xyz = truth, xyz
        put = self._state
        put[0](state.time)
        put[1](state.counts)
        put[2](state.theta1)
        put[3](cmd.value)
        put[4](applied.value)
        if self._truth:
            put[5](state.true_theta1)
            put[6](state.true_theta1_dot)
        if self._xyz:
            put[-1](state.platform_xyz)

    def telemetry(self, k: int, telemetry: dict) -> None:
        for key, value in telemetry.items():
            self.lists.setdefault(key, []).append(np.asarray(value))

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for key, rows in self.lists.items():
            # np.array is five times faster than np.stack on many small arrays; np.stack
            # raises, naming the shape, if a key's shape changed during the run
            arr = np.array(rows)
            out[key] = np.stack(rows) if arr.dtype == object else arr
        return out

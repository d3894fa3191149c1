"""What every controller shares, and the one loop that runs one on a :class:`Backend`.

A controller turns the :class:`~falcon_twin.backends.base.State` of one control period into a
:class:`~falcon_twin.backends.base.Command`; it sees nothing but the Backend interface
(``read``/``write``/``step``), so the same object drives the simulator and the hardware.
:class:`Controller` holds the period's template (estimate, law, safety layer, command);
:func:`run` is the period loop (update, write, record, hooks, stop?, step), with stop
conditions and a per-period hook, and :class:`RunData` its record. Every closed-loop runner of
the package calls it (the ellipse, the guidance plan, the gain-tuning segments, the excitation
of system identification through :class:`OpenLoop`).
"""

from __future__ import annotations

import operator
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon_twin import kinematics
from falcon_twin.backends.base import Backend, Command, State
from falcon_twin.control import kernels
from falcon_twin.logs import RunLogWriter
from falcon_twin.params import FalconParams
from falcon_twin.pointkin import PointKinematics

__all__ = ["ESTOP", "Controller", "OpenLoop", "PlatformEstimator", "RunData", "TelemetryLog",
           "gravity_vector", "run"]


def gravity_vector(gravity) -> tuple[float, float, float]:
    """The gravity vector ``(3,)`` m/s^2 of the base frame a controller compensates (as
    :func:`falcon_twin.model.build` and :func:`falcon_twin.dynamics.gravity` take it), as a
    tuple of floats; ``ValueError`` unless three finite values."""
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gravity must be three finite values in m/s^2, got {gravity!r}")
    return tuple(float(v) for v in g)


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


class Controller:
    """Base class: :meth:`reset` at the start of a run, :meth:`update` once per period.

    :meth:`update` is the period's template, the same for every controller of the package:

    1. ``t``, the time since :meth:`reset`; once the safety layer has latched its emergency
       stop, zero duty and nothing else (where :attr:`idle_when_stopped`);
    2. :meth:`estimate`: the joint angles and rates (the :class:`~falcon_twin.control.
       direction_observer.DirectionObserver` where there is one, else ``state.theta1`` and
       the velocity estimator's rates), then the platform position by forward geometry
       (:class:`PlatformEstimator`);
    3. :meth:`law`, the varying step: the controller's own law, from the reference or the
       fixtures to a duty (it sets :attr:`telemetry`);
    4. the safety layer (:meth:`~falcon_twin.control.safety.SafetyLayer.duty`), with a NaN
       position where forward geometry failed; the command.

    A controller with a compiled fast path sets ``_fast`` in :meth:`start` and implements
    ``_update_fast`` (the same steps, tested against the template). :meth:`reset` restarts
    the clock, the velocity estimator and the platform estimate, then calls :meth:`start`.
    A controller without a platform estimate (:class:`OpenLoop`) overrides both.

    ``telemetry`` holds the arrays of the last update that :func:`run` records (for example
    the reference and the estimated platform position); keys must stay the same all run.
    """

    params: FalconParams
    dt: float
    safety = None  #: the :class:`~falcon_twin.control.safety.SafetyLayer`
    estimator = None  #: the joint-velocity estimator (None: the law measures the rates)
    observer = None  #: a DirectionObserver for single-channel encoders (None: none)
    #: the telemetry key a run log records as the reference (:func:`run`)
    log_reference = "x_ref"
    #: after the safety layer's emergency stop, :meth:`update` returns zero duty at once
    #: (False: the estimate and the law go on, so their telemetry does)
    idle_when_stopped = True

    def __init__(self) -> None:
        self.telemetry: dict[str, np.ndarray] = {}
        self._t0 = 0.0
        self._fast = False

    @property
    def stopped(self) -> bool:
        """True once the controller's safety layer latched its emergency stop."""
        safety = self.safety
        return bool(safety is not None and safety.estopped)

    def telemetry_log(self) -> dict[str, np.ndarray] | None:
        """The telemetry of every update since :meth:`reset` as ``(n, ...)`` arrays, when the
        controller keeps it itself (a fast path's :class:`TelemetryLog`); None otherwise, and
        :func:`run` records ``telemetry`` each period."""
        return None

    def reset(self, state: State) -> None:
        """Start a run at ``state``: the clock, the velocity estimator and the platform
        estimate (from the observer's angles where there is one), then :meth:`start`."""
        self._t0 = state.time
        if self.estimator is not None:
            self.estimator.reset()
        self.platform = PlatformEstimator(self.params)
        self.platform.update(state.theta1 if self.observer is None else self.observer.reset(state))
        self._fast = False
        self.start(state)

    def start(self, state: State) -> None:
        """The controller's own part of :meth:`reset` (its law's state); ``self.platform``
        already holds the start position."""

    def update(self, state: State) -> Command:
        """One period: the template of the class docstring."""
        if self._fast:
            return self._update_fast(state)
        t = state.time - self._t0
        if self.idle_when_stopped and self.safety.estopped:  # latched: no more work, motors off
            return Command.pwm(np.zeros(3))
        angles, w = self.estimate(state)
        x = self.platform.update(angles)
        duty, w = self.law(t, state, angles, x, w)
        xyz = x if self.platform.ok else np.full(3, np.nan)
        duty = self.safety.duty(duty, w, xyz=xyz, jacobian=self.platform.jacobian, time=t)
        return Command.pwm(duty)

    def estimate(self, state: State) -> tuple[np.ndarray, np.ndarray | None]:
        """``(angles, rates)`` of the joints, rad and rad/s ``(3,)``: the observer's where
        there is one (single-channel encoders: the model decides each edge's direction), else
        the measured angles and the velocity estimator's rates (None without an estimator)."""
        if self.observer is not None:
            angles = self.observer.update(state)
            return angles, self.observer.theta1_dot
        w = None if self.estimator is None else self.estimator.update(state.counts)
        return np.asarray(state.theta1, dtype=float), w

    def law(self, t: float, state: State, angles: np.ndarray, x: np.ndarray,
            w: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The controller's law at ``t`` (s since reset) from the joint ``angles``, the
        platform position ``x`` (m; ``self.platform.jacobian`` its Jacobian) and the joint
        rates ``w`` (rad/s, None where the law measures them itself): returns ``(duty, w)``,
        the duty (3,) before the safety layer and the rates the safety layer checks; sets
        :attr:`telemetry`."""
        raise NotImplementedError(f"{type(self).__name__} implements neither law() nor update()")


class OpenLoop(Controller):
    """Plays a table of PWM duties, one row per period, with no feedback (the excitation runs
    of system identification, :func:`falcon_twin.twin.excite.run_excitation`).

    ``duties`` ``(n, 3)`` in [-1, 1]; :func:`run` for at most ``n`` periods. No safety layer
    and no telemetry: what is played is what was planned.
    """

    def __init__(self, params: FalconParams, dt: float, duties) -> None:
        super().__init__()
        table = np.asarray(duties, dtype=float)
        if table.ndim != 2 or table.shape[1] != 3 or len(table) == 0:
            raise ValueError(f"duties must be a non-empty (n, 3) array, got shape {table.shape}")
        self.params = params
        self.dt = float(dt)
        self.duties = table
        self._k = 0

    def reset(self, state: State) -> None:
        self._k = 0

    def update(self, state: State) -> Command:
        if self._k >= len(self.duties):
            raise ValueError(f"OpenLoop played all {len(self.duties)} rows of its table: run it "
                             f"for at most {len(self.duties) * self.dt:g} s")
        u = self.duties[self._k]
        self._k += 1
        return Command.pwm(u)


@dataclass
class RunData:
    """Arrays of one run, one row per control period (SI units), and how it ended.

    ``stop_reason`` is None when the run lasted its whole duration, else why it ended early
    (the emergency stop, or what a stop condition returned, :func:`run`); ``stopped_at``
    (s, backend time) is the time of an emergency stop that ended it.
    """

    params: FalconParams
    data: dict[str, np.ndarray] = field(default_factory=dict)
    wall_time: float = 0.0
    stopped_at: float | None = None  # s, backend time of an emergency stop that ended the run
    stop_reason: str | None = None

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]

    def __contains__(self, key: str) -> bool:
        return key in self.data

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        np.savez_compressed(path, **self.data)
        return path


#: the stop reason of a run ended by the controller's emergency stop (:func:`run`)
ESTOP = "emergency stop of the safety layer"


def run(
    backend: Backend,
    controller: Controller,
    duration: float,
    *,
    home: bool = True,
    until: Callable[[State, dict], bool | str | None] | None = None,
    on_period: Callable[[State, dict], None] | None = None,
    stop_on_estop: bool = True,
    log_path=None,
    log_meta: dict | None = None,
    log=None,
    progress: bool | str = False,
) -> RunData:
    """Run ``controller`` on an open ``backend`` for ``duration`` seconds of backend time.

    Each period: ``controller.update(state)``; the command written; the period recorded;
    ``on_period``; the stop conditions; the backend steps. The motors are stopped (zero duty)
    when the run ends or fails (an exception of the backend or a hook propagates).

    Records per period: ``time``, ``counts``, ``theta1``, ``duty`` (what the controller asked),
    ``applied`` (what the backend applied), every key of ``controller.telemetry``, and on a
    simulator the ground truth ``true_theta1``, ``true_theta1_dot``, ``platform_xyz``.

    Parameters
    ----------
    home : start from :meth:`Backend.home` (else from :meth:`Backend.read`).
    until : ``until(state, telemetry)`` after each period is recorded: True or a non-empty
        string (the reason, ``RunData.stop_reason``) ends the run there, before the step.
    on_period : ``on_period(state, telemetry)`` after each period is recorded, before the
        stop conditions: what a caller adds to the period (an operator's force on the plant,
        events, the live view :class:`falcon_twin.replay.live.LiveView`); it must not change
        ``state`` or ``telemetry``.
    stop_on_estop : end the run at the period where the controller's safety layer latched its
        emergency stop (``RunData.stopped_at`` is then that time).
    log_path, log_meta : write every period to a run log in the format shared by all
        backends (:class:`falcon_twin.logs.RunLogWriter`, CSV), with the telemetry's
        ``controller.log_reference`` and ``x_est`` as reference and estimate and ``log_meta``
        in its metadata; or ``log``, an open writer the caller closes.
    progress : a progress bar (tqdm) on stderr; a string names the bar (default: the
        controller's class).
    """
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration!r}")
    if log is not None and log_path is not None:
        raise ValueError("give log_path or log (an open RunLogWriter), not both")
    state = backend.home() if home else backend.read()
    controller.reset(state)
    n = int(round(duration / backend.control_period))
    steps = range(n)
    if progress:
        desc = progress if isinstance(progress, str) else type(controller).__name__
        steps = tqdm(steps, desc=desc, unit="step")
    writer = log
    if log_path is not None:
        writer = RunLogWriter(log_path, backend.params, backend=type(backend).__name__,
                              controller=type(controller).__name__, **(log_meta or {}))
    own_log = controller.telemetry_log() is not None  # the controller keeps its telemetry
    # the telemetry dict is built only where something reads it (a fast path's is a view)
    wants_telemetry = (writer is not None or on_period is not None or until is not None
                       or not own_log)
    rec = _Recorder(state, telemetry=not own_log)
    ref_key = controller.log_reference
    tel = None
    stopped_at = reason = None
    update, write, record, step = controller.update, backend.write, rec.row, backend.step
    start = _time.perf_counter()
    try:
        for _ in steps:
            cmd = update(state)
            if wants_telemetry:
                tel = controller.telemetry
            if writer is not None:
                writer.record(state, reference=tel.get(ref_key), xyz_estimate=tel.get("x_est"))
            record(state, cmd, write(cmd), tel)
            if on_period is not None:
                on_period(state, tel)
            if stop_on_estop and controller.stopped:
                stopped_at, reason = state.time, ESTOP
                break
            if until is not None:
                stop = until(state, tel)
                if stop:
                    reason = stop if isinstance(stop, str) else "stop condition (until)"
                    break
            state = step()
    finally:
        backend.write(Command.pwm(np.zeros(3)))
        if writer is not None and writer is not log:
            writer.close()
    data = rec.arrays()
    if own_log:
        data.update(controller.telemetry_log())
    return RunData(backend.params, data, wall_time=_time.perf_counter() - start,
                   stopped_at=stopped_at, stop_reason=reason)


class _Recorder:
    """The per-period records of :func:`run`: references to each period's arrays (the backend
    hands out fresh ones, and so do the controllers' telemetry dicts), stacked once at the
    end (appending a reference and stacking costs less than writing rows into arrays)."""

    def __init__(self, state: State, *, telemetry: bool) -> None:
        keys = ["time", "counts", "theta1", "duty", "applied"]
        self._truth = state.true_theta1 is not None
        self._xyz = state.platform_xyz is not None
        keys += ["true_theta1", "true_theta1_dot"] if self._truth else []
        keys += ["platform_xyz"] if self._xyz else []
        self.lists: dict[str, list] = {key: [] for key in keys}
        self._put = [self.lists[key].append for key in keys]
        self._telemetry = telemetry
        self._tel: list | None = None  # (key, append) of each telemetry key, from period 0

    def row(self, state: State, cmd: Command, applied: Command, telemetry) -> None:
        put = self._put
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
        if self._telemetry:
            tel = self._tel
            if tel is None or len(telemetry) != len(tel):
                tel = self._telemetry_keys(telemetry)
            for key, append in tel:
                append(telemetry[key])

    def _telemetry_keys(self, telemetry: dict) -> list:
        if self._tel is not None:
            raise ValueError(f"the controller's telemetry keys changed during the run: "
                             f"{sorted(k for k, _ in self._tel)} then {sorted(telemetry)}")
        self._tel = [(key, self.lists.setdefault(key, []).append) for key in telemetry]
        return self._tel

    def arrays(self) -> dict[str, np.ndarray]:
        out = {}
        for key, rows in self.lists.items():
            if not rows:  # a telemetry-free controller
                continue
            if key == "applied" and all(map(operator.is_, rows, self.lists["duty"])):
                out[key] = out["duty"].copy()  # every command applied as it was asked
                continue
            # np.array is five times faster than np.stack on many small arrays; np.stack
            # raises, naming the shape, if a key's shape changed during the run
            arr = np.array(rows)
            out[key] = np.stack(rows) if arr.dtype == object else arr
        return out

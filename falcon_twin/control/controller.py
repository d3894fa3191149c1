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
from falcon_twin.control.pointkin import PointKinematics
from falcon_twin.params import FalconParams

__all__ = ["Controller", "PlatformEstimator", "RunData", "run"]


class PlatformEstimator:
    """Platform position and Jacobian from measured angles by forward geometry (ERRATA,
    forward geometry), warm-started with the previous solution.

    The fast scalar Newton of :class:`~falcon_twin.control.pointkin.PointKinematics` runs
    first; if it fails the batch :func:`falcon_twin.kinematics.forward` retries from the
    previous solution. When both fail the last good position is kept and ``ok`` is False.
    """

    def __init__(self, params: FalconParams, guess=None) -> None:
        self.params = params
        self.kin = PointKinematics(params)
        self.xyz = (
            kinematics.default_guess(params) if guess is None else np.asarray(guess, dtype=float)
        )
        self.jacobian = kinematics.jacobian(params, xyz=self.xyz)
        self.ok = True

    def update(self, theta1) -> np.ndarray:
        res = self.kin.track(theta1, self.xyz)
        if res is None:
            fk = kinematics.forward(self.params, theta1, self.xyz, max_iter=20)
            if bool(fk.converged):
                res = fk.xyz, kinematics.jacobian(self.params, xyz=fk.xyz)
        self.ok = res is not None
        if self.ok:
            self.xyz, self.jacobian = res
        return self.xyz.copy()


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
    rows: dict[str, list] = {}

    def record(key, value):
        rows.setdefault(key, []).append(np.asarray(value))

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
    start = _time.perf_counter()
    try:
        for _ in steps:
            cmd = controller.update(state)
            if writer is not None:
                writer.record(state, reference=controller.telemetry.get("x_ref"),
                              xyz_estimate=controller.telemetry.get("x_est"))
            applied = backend.write(cmd)
            record("time", state.time)
            record("counts", state.counts)
            record("theta1", state.theta1)
            record("duty", cmd.value)
            record("applied", applied.value)
            for key, value in controller.telemetry.items():
                record(key, value)
            if state.true_theta1 is not None:
                record("true_theta1", state.true_theta1)
                record("true_theta1_dot", state.true_theta1_dot)
            if state.platform_xyz is not None:
                record("platform_xyz", state.platform_xyz)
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
    log = RunData(backend.params, {k: np.stack(v) for k, v in rows.items()})
    log.wall_time = _time.perf_counter() - start
    log.stopped_at = stopped_at
    return log

"""Haptic force control of the platform position (thesis 6.1, Fig 18).

The thesis's feasibility test on the original Falcon commanded a Cartesian force proportional
to the position error, ``F = K_p (x* - x)`` (Fig 18), and proposed adding a derivative term (to
cut the lag of Fig 19) and an integral term (to remove steady-state error). Here:

    F = K_p (x* - x) + K_i int (x* - x) dt + K_d (x*_dot - x_dot)       (Fig 18, 6.2)

with ``x`` from forward geometry of the measured angles (warm-started with the previous
solution), ``x_dot = J theta1_dot`` (eq 21) from the encoder velocity estimate, ``F`` saturated
in norm to ``force_limit``, ``tau = J^T F`` (eq 21, ERRATA E5), torques clipped to
``torque_limit``, then converted to PWM through the drive model (thesis 5.2) and passed through
the :class:`~falcon_twin.control.safety.SafetyLayer`. ``derivative_on="measurement"`` uses
``-K_d x_dot`` instead (no reference velocity). Optional gravity compensation adds
``dynamics.gravity`` (eq 42) to ``tau``.

With ``fast=True`` (the default) each period runs through the compiled kernels of
:mod:`falcon_twin.control.kernels` (estimator, forward geometry, PID, drive model, the safety
layer's pass-through test) and the reference is read from a :class:`~falcon_twin.control.
trajectory.PeriodTable`; the plain code below stays the reference, which
``tests/test_control_fast.py`` compares it with period by period (an ``observer`` runs as it
is, plain). The fast path needs the package's own estimator and a sphere or box fixture (or
none); otherwise the plain path runs.
"""

from __future__ import annotations

import numba
import numpy as np

try:  # numba's own key of an argument's type (private: a numba without it keeps the dispatcher)
    from numba._dispatcher import compute_fingerprint as _fingerprint
except ImportError:  # pragma: no cover - another numba
    _fingerprint = None

from falcon_twin.backends.base import Command, State
from falcon_twin.control import drive, kernels
from falcon_twin.control.controller import (
    Controller,
    PlatformEstimator,
    TelemetryLog,
    gravity_vector,
)
from falcon_twin.control.direction_observer import DirectionObserver
from falcon_twin.control.gains import FORCE_LIMIT, HAND_TUNED
from falcon_twin.control.pid import PID
from falcon_twin.control.safety import SafetyLayer
from falcon_twin.control.trajectory import PeriodTable, Trajectory
from falcon_twin.control.velocity_loop import VelocityEstimator
from falcon_twin.dynamics import GRAVITY
from falcon_twin.params import FalconParams

__all__ = ["HapticController"]

#: columns of the fast path's telemetry rows (:class:`TelemetryLog`); the duty follows
_LAYOUT = {"x_ref": (0, 3), "v_ref": (3, 6), "x_est": (6, 9), "force": (9, 12),
           "tau": (12, 15), "theta1_dot_est": (15, 18), "theta1_est": (18, 21)}


class HapticController(Controller):
    """Cartesian PID force controller of Fig 18.

    Parameters
    ----------
    params, dt : the robot and the control period (s).
    trajectory : the reference, ``trajectory(t) -> (x*, x*_dot)`` (m, m/s), ``t`` from reset.
    kp : N/m; ki : N/(m s); kd : N s/m; scalar or per axis ``(3,)``; default the hand-tuned
        set :data:`falcon_twin.control.gains.HAND_TUNED` (200 N/m, 2000 N/(m s), 20 N s/m).
    force_limit : N, bound on ``|F|`` (norm); also the PID's per-axis output limit; default
        :data:`falcon_twin.control.gains.FORCE_LIMIT` (10 N).
    torque_limit : N m per joint (default the driver's current limit).
    gravity_compensation : add ``G(theta)`` (eq 42) to the torques.
    gravity : the gravity vector (3,) m/s^2 of the base frame that ``G`` compensates (default
        :data:`falcon_twin.dynamics.GRAVITY`, ``(0, 0, -9.81)``; the model's, when
        :func:`falcon_twin.model.build` was given another).
    safety : the safety layer (default: one with default limits and no fixture).
    estimator : joint-velocity estimator from the counts.
    observer : a :class:`~falcon_twin.control.direction_observer.DirectionObserver` for
        single-channel encoders: its angles and rates replace ``state.theta1`` and the count
        velocity (the board's counts run the wrong way while a leg is back-driven).
    fast : run the compiled fast path where it applies (see the module docstring); False:
        the plain reference code every period.
    """

    def __init__(
        self,
        params: FalconParams,
        dt: float,
        trajectory: Trajectory,
        *,
        kp=HAND_TUNED["kp"],
        ki=HAND_TUNED["ki"],
        kd=HAND_TUNED["kd"],
        force_limit: float = FORCE_LIMIT,
        torque_limit: float | None = None,
        gravity_compensation: bool = False,
        gravity=GRAVITY,
        derivative_on: str = "error",
        safety: SafetyLayer | None = None,
        estimator: VelocityEstimator | None = None,
        observer: DirectionObserver | None = None,
        fast: bool = True,
    ) -> None:
        self._log: TelemetryLog | None = None
        super().__init__()
        if derivative_on not in ("error", "measurement"):
            raise ValueError(f"derivative_on must be 'error' or 'measurement', got "
                             f"{derivative_on!r}")
        if not force_limit > 0:
            raise ValueError(f"force_limit must be positive, got {force_limit!r}")
        self.params = params
        self.dt = float(dt)
        self.trajectory = self._template = trajectory
        self.force_limit = float(force_limit)
        lim = drive.torque_limit(params)
        self.torque_limit = lim if torque_limit is None else min(float(torque_limit), lim)
        self.gravity_compensation = bool(gravity_compensation)
        self.gravity = gravity_vector(gravity)
        self.derivative_on = derivative_on
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (3,)).copy()
        self.pid = PID(kp, ki, 0.0, dt=dt, n=3,
                       output_limits=(-self.force_limit, self.force_limit))
        self.safety = safety or SafetyLayer(params)
        self.estimator = estimator or VelocityEstimator(params, dt)
        self.platform = PlatformEstimator(params)
        self.observer = observer
        self.fast = bool(fast)
        self._target = None

    @property
    def telemetry(self) -> dict:
        """The arrays of the last update (see :class:`Controller`)."""
        return self._telemetry if self._log is None else self._log.last()

    @telemetry.setter
    def telemetry(self, value: dict) -> None:
        self._telemetry = value

    def telemetry_log(self):
        return None if self._log is None else self._log.arrays()

    def _fast_ready(self) -> bool:
        """Set up the fast path for this run; False where only the plain path applies."""
        if not (self.fast and type(self.estimator) is VelocityEstimator and self.pid.n == 3
                and self.safety.packed() is not None):
            return False
        fixture = self.safety.config.fixture
        self._table = PeriodTable(self.trajectory, self.dt,
                                  flag=None if fixture is None else fixture.contains)
        self._K = kernels.pack_kinematics(self.params)
        self._D = kernels.pack_drive(self.params)
        self._C = np.array([*self.kd, self.force_limit, self.torque_limit,
                            float(self.gravity_compensation),
                            float(self.derivative_on == "error"), *self.gravity])
        self._est = np.array([self.params.counts_per_radian, self.estimator.dt,
                              self.estimator.tau, float(self.observer is None)])
        self._W = np.zeros(42)  # the kernels' work array
        self._haptic_step = None  # the kernel's entry point for this run (_step_kernel)
        self._table_rows()
        self._pack()
        return True

    def _table_rows(self) -> None:
        """The reference table's arrays the kernel reads (again after a plain lookup, which
        may have extended the table)."""
        table = self._table
        self._rows = (*table.rows, table.ok)

    def _pack(self) -> None:
        self._gains, self._modes = self.pid.packed()
        self._version = self.pid.version
        self._P = kernels.pack_haptic(self._K, self._D, self.safety.packed(), self._C,
                                      self._gains, self._modes, self._est,
                                      (self._table.dt, self._table.tol))

    def start(self, state: State) -> None:
        self.pid.reset()
        self._target = self.platform.xyz.copy()
        self.trajectory = self._template.bind_start(self._target)  # open lead-in starts here
        self._log = TelemetryLog(_LAYOUT, scratch=3) if self._fast_ready() else None
        self._fast = self._log is not None

    def _update_fast(self, state: State) -> Command:
        """:meth:`update` through the compiled kernels; the same steps in the same order."""
        t = state.time - self._t0
        log, safety = self._log, self.safety
        if safety.estopped:  # latched: no more work, motors off
            log.repeat()
            return Command.pwm(np.zeros(3))
        if self.pid.version != self._version:  # gains changed (PID.set_gains)
            self._pack()
        est, platform = self.estimator, self.platform
        if self.observer is None:
            w = est.velocity
            theta = np.asarray(state.theta1, dtype=float)
        else:  # single-channel encoders: the model decides each edge's direction
            theta = np.asarray(self.observer.update(state), dtype=float)
            w = np.array(self.observer.theta1_dot, dtype=float)
        row = log.new_row()
        tx, tv, tok = self._rows
        # the reference from the table when it vouches for this period's row (inside the
        # fixture: accepted as it is), else status 4 and the plain way below
        args = (self._P, tx, tv, tok, t, self.pid._state, est._history, est._meta, w,
                state.counts, theta, platform.xyz, platform.jacobian, row, self._W)
        if self._haptic_step is not None and type(t) is float and self._fingerprints == (
                _fingerprint(w), _fingerprint(args[9]), _fingerprint(theta)):
            status = self._haptic_step(*args)
        else:
            status = self._step_kernel(args)
        if status == 0:  # the common period: the kernel did everything, the layer passed it
            platform.ok = True
            self._target = row[0:3]  # the accepted target (a row no later period rewrites)
            safety.passed()
            return Command._of("pwm", row[21:24])  # finite: safety_passes checked it
        table = self._table
        x_ref = None  # read by the kernel from the table
        if status == 4:
            hit = table.lookup(t)
            self._table_rows()
            x_ref, v_ref = self.trajectory(t) if hit is None else hit[:2]
            x_ref, v_ref = self._accept(x_ref, v_ref, t)
            status = kernels.haptic_period(
                self._P, self.pid._state, est._history, est._meta, w, state.counts, theta,
                x_ref, v_ref, platform.xyz, platform.jacobian, row, self._W)
        ok = True
        if status == 3:  # Newton failed: the batch retry, then the force law
            if x_ref is None:  # the table's row the kernel read
                x_ref, v_ref = table.lookup(t)[:2]
                self._table_rows()
            ok = platform.update_fast(theta, retry_only=True)
            status = kernels.haptic_act(self._K, self._D, self.safety.packed(), self._C,
                                        self._gains, self.pid._state, self._modes, x_ref,
                                        v_ref, platform.xyz, platform.jacobian, w, theta, ok,
                                        row)
        else:
            platform.ok = True
        self._target = row[0:3]  # the accepted target (a row no later period rewrites)
        duty = row[21:24]
        if status == 2:  # as the plain PID refuses it
            raise ValueError(f"the PID's inputs must be finite, got x_ref={row[0:3]}, "
                             f"x={platform.xyz}, theta1_dot={w}")
        if status == 1:  # an intervention: the plain layer decides and reports
            duty = safety.duty(duty.copy(), w.copy(),
                               xyz=platform.xyz.copy() if ok else np.full(3, np.nan),
                               jacobian=platform.jacobian.copy(), time=t)
        else:
            safety.passed()
        return Command.pwm(duty)

    def _step_kernel(self, args: tuple) -> int:
        """:func:`~falcon_twin.control.kernels.haptic_step` through numba's dispatcher (which
        types every argument), keeping its compiled entry point for these argument types
        (as :func:`falcon_twin.plant.fast.entry_point`): :meth:`_update_fast` calls that
        directly (0.6 us less a period) while the rates, the state's counts and the angles
        keep the types they had here (their numba fingerprints; the time a Python float; the
        controller's own arrays keep theirs all run)."""
        status = kernels.haptic_step(*args)
        overload = kernels.haptic_step.overloads.get(tuple(numba.typeof(a) for a in args))
        if overload is not None and _fingerprint is not None and type(args[4]) is float:
            self._haptic_step = overload.entry_point
            self._fingerprints = tuple(_fingerprint(args[k]) for k in (8, 9, 10))
        return status

    def _accept(self, x_ref, v_ref, t):
        """The reference the safety layer accepts: a refused one holds the last accepted
        target at rest, a clipped one is held at rest where it was clipped."""
        accepted = self.safety.target(x_ref, time=t)
        if accepted is None:  # refused: hold the last accepted target
            return self._target, np.zeros(3)
        if not np.array_equal(accepted, x_ref):
            v_ref = np.zeros(3)
        return accepted, v_ref

    def law(self, t, state, angles, x, w):
        """Fig 18 with the D and I terms of 6.2: the accepted reference, the PID force, its
        torques and the drive's duty (the plain path)."""
        x_ref, v_ref = self._accept(*self.trajectory(t), t)
        self._target = x_ref
        J = self.platform.jacobian
        v = J @ w  # eq 21
        if self.derivative_on == "error":
            d_term = self.kd * (v_ref - v)
        else:
            d_term = -self.kd * v
        F = self.pid.update(x_ref, x, feedforward=d_term)  # Fig 18 (+ D and I, 6.2)
        norm = np.linalg.norm(F)
        if norm > self.force_limit:
            F = F * (self.force_limit / norm)
        tau = J.T @ F  # tau = J^T F (eq 21, ERRATA E5)
        if self.gravity_compensation:
            G = self.platform.kin.gravity(x, self.gravity)  # eq 42
            if G is not None:
                tau = tau + G
        tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        duty = drive.torque_to_duty(self.params, tau, w)  # thesis 5.2, inverted
        self.telemetry = {
            "x_ref": x_ref, "v_ref": v_ref, "x_est": x, "force": F, "tau": tau,
            "theta1_dot_est": w, "theta1_est": angles,
        }
        return duty, w

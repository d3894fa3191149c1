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
"""

from __future__ import annotations

import numpy as np

from falcon_twin.backends.base import Command, State
from falcon_twin.control import drive
from falcon_twin.control.controller import Controller, PlatformEstimator
from falcon_twin.control.direction_observer import DirectionObserver
from falcon_twin.control.pid import PID
from falcon_twin.control.safety import SafetyLayer
from falcon_twin.control.trajectory import Trajectory
from falcon_twin.control.velocity_loop import VelocityEstimator
from falcon_twin.params import FalconParams

__all__ = ["HapticController"]


class HapticController(Controller):
    """Cartesian PID force controller of Fig 18.

    Parameters
    ----------
    params, dt : the robot and the control period (s).
    trajectory : the reference, ``trajectory(t) -> (x*, x*_dot)`` (m, m/s), ``t`` from reset.
    kp : N/m; ki : N/(m s); kd : N s/m; scalar or per axis ``(3,)``.
    force_limit : N, bound on ``|F|`` (norm); also the PID's per-axis output limit.
    torque_limit : N m per joint (default the driver's current limit).
    gravity_compensation : add ``G(theta)`` (eq 42) to the torques.
    safety : the safety layer (default: one with default limits and no fixture).
    estimator : joint-velocity estimator from the counts.
    observer : a :class:`~falcon_twin.control.direction_observer.DirectionObserver` for
        single-channel encoders: its angles and rates replace ``state.theta1`` and the count
        velocity (the board's counts run the wrong way while a leg is back-driven).
    """

    def __init__(
        self,
        params: FalconParams,
        dt: float,
        trajectory: Trajectory,
        *,
        kp=300.0,
        ki=0.0,
        kd=0.0,
        force_limit: float = 10.0,
        torque_limit: float | None = None,
        gravity_compensation: bool = False,
        derivative_on: str = "error",
        safety: SafetyLayer | None = None,
        estimator: VelocityEstimator | None = None,
        observer: DirectionObserver | None = None,
    ) -> None:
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
        self.derivative_on = derivative_on
        self.kd = np.broadcast_to(np.asarray(kd, dtype=float), (3,)).copy()
        self.pid = PID(kp, ki, 0.0, dt=dt, n=3,
                       output_limits=(-self.force_limit, self.force_limit))
        self.safety = safety or SafetyLayer(params)
        self.estimator = estimator or VelocityEstimator(params, dt)
        self.platform = PlatformEstimator(params)
        self.observer = observer
        self._t0 = 0.0
        self._target = None

    def reset(self, state: State) -> None:
        self._t0 = state.time
        self.pid.reset()
        self.estimator.reset()
        self.platform = PlatformEstimator(params=self.params)
        self.platform.update(state.theta1 if self.observer is None else self.observer.reset(state))
        self._target = self.platform.xyz.copy()
        self.trajectory = self._template.bind_start(self._target)  # open lead-in starts here

    def update(self, state: State) -> Command:
        t = state.time - self._t0
        if self.safety.estopped:  # latched: no more work, motors off
            return Command.pwm(np.zeros(3))
        x_ref, v_ref = self.trajectory(t)
        accepted = self.safety.target(x_ref, time=t)
        if accepted is None:  # refused: hold the last accepted target
            x_ref, v_ref = self._target, np.zeros(3)
        else:
            if not np.array_equal(accepted, x_ref):
                v_ref = np.zeros(3)
            x_ref = accepted
        self._target = x_ref
        if self.observer is None:
            w = self.estimator.update(state.counts)
            self.platform_angles = np.asarray(state.theta1, dtype=float)
        else:  # single-channel encoders: the model decides each edge's direction
            self.platform_angles = self.observer.update(state)
            w = self.observer.theta1_dot
        x = self.platform.update(self.platform_angles)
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
            G = self.platform.kin.gravity(x)  # eq 42
            if G is not None:
                tau = tau + G
        tau = np.clip(tau, -self.torque_limit, self.torque_limit)
        duty = drive.torque_to_duty(self.params, tau, w)  # thesis 5.2, inverted
        if not self.platform.ok:
            xyz_for_safety = np.full(3, np.nan)
        else:
            xyz_for_safety = x
        duty = self.safety.duty(duty, w, xyz=xyz_for_safety, jacobian=J, time=t)
        self.telemetry = {
            "x_ref": x_ref, "v_ref": v_ref, "x_est": x, "force": F, "tau": tau,
            "theta1_dot_est": w, "theta1_est": self.platform_angles,
        }
        return Command.pwm(duty)

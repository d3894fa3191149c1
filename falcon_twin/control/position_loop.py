"""Position control through the inverse geometric model (thesis 6.3 and 7, Fig 20).

Cartesian trajectory ``x*(t)`` -> IGM (eqs 8-13, ERRATA E1-E3) -> joint-angle references
``theta*`` -> joint-velocity references

    w* = J^-1 x*_dot + k_position (theta* - theta)          (eq 21: theta_dot = J^-1 p_dot)

-> per-motor velocity PID (:class:`~falcon_twin.control.velocity_loop.VelocityLoop`) -> PWM, with
an optional gravity feed-forward: the duty that produces ``G(theta)`` (eq 42) at standstill.
Targets pass through the safety layer's fixture; a target the IGM cannot reach within the joint
limits is refused (the last good one is held).
"""

from __future__ import annotations

import numpy as np

from falcon_twin import dynamics
from falcon_twin.backends.base import State
from falcon_twin.control import drive
from falcon_twin.control.controller import Controller, PlatformEstimator, gravity_vector
from falcon_twin.control.safety import SafetyLayer
from falcon_twin.control.trajectory import Trajectory
from falcon_twin.control.velocity_loop import VelocityLoop
from falcon_twin.params import FalconParams
from falcon_twin.pointkin import PointKinematics

__all__ = ["PositionLoop", "gravity_duty"]


def gravity_duty(params: FalconParams, xyz, kin: PointKinematics | None = None, *,
                 gravity=dynamics.GRAVITY) -> np.ndarray:
    """Duty that holds the gravity torques ``G`` (eq 42) of the gravity vector ``gravity``
    (3,) m/s^2 at standstill (thesis 5.2 inverted); with ``kin`` the scalar fast path computes
    ``G`` (zero duty where ``xyz`` is unreachable)."""
    if kin is None:
        G = dynamics.gravity(params, xyz=xyz, gravity=gravity)
    else:
        G = kin.gravity(xyz, gravity)
        if G is None:
            return np.zeros(3)
    return drive.torque_to_duty(params, G, np.zeros(3))


class PositionLoop(Controller):
    """Fig 20 position loop.

    Parameters
    ----------
    params, dt : the robot and the control period (s).
    trajectory : ``trajectory(t) -> (x*, x*_dot)``, ``t`` from reset.
    k_position : 1/s, joint-angle error to velocity-reference gain.
    velocity_loop : the inner loop (default :class:`VelocityLoop` with its default gains).
    gravity_feedforward : add :func:`gravity_duty` at the measured position.
    gravity : the gravity vector (3,) m/s^2 of the base frame it holds (default
        :data:`falcon_twin.dynamics.GRAVITY`).
    safety : the safety layer.
    """

    def __init__(
        self,
        params: FalconParams,
        dt: float,
        trajectory: Trajectory,
        *,
        k_position: float = 20.0,
        velocity_loop: VelocityLoop | None = None,
        gravity_feedforward: bool = True,
        gravity=dynamics.GRAVITY,
        safety: SafetyLayer | None = None,
    ) -> None:
        super().__init__()
        if not k_position >= 0:
            raise ValueError(f"k_position must be non-negative, got {k_position!r}")
        self.params = params
        self.dt = float(dt)
        self.trajectory = self._template = trajectory
        self.k_position = float(k_position)
        self.velocity_loop = velocity_loop or VelocityLoop(params, dt)
        self.gravity_feedforward = bool(gravity_feedforward)
        self.gravity = gravity_vector(gravity)
        self.safety = safety or SafetyLayer(params)
        self.platform = PlatformEstimator(params)
        self.kin = PointKinematics(params)
        self._theta_ref = np.zeros(3)
        self._target = np.zeros(3)

    def start(self, state: State) -> None:
        self.velocity_loop.reset()
        self._target = self.platform.xyz.copy()
        self.trajectory = self._template.bind_start(self._target)  # open lead-in starts here
        self._theta_ref = np.asarray(state.theta1, dtype=float).copy()

    def law(self, t, state, angles, x, w):
        """Fig 20: the accepted target through the IGM to joint references, the joint-velocity
        references, the velocity loop (it measures the rates) with the gravity feed-forward."""
        x_ref, v_ref = self.trajectory(t)
        accepted = self.safety.target(x_ref, time=t)
        if accepted is not None and not np.array_equal(accepted, x_ref):
            v_ref = np.zeros(3)
        ik = self.kin.inverse(accepted) if accepted is not None else None  # IGM, eqs 8-13
        if ik is None or not self.kin.within_limits(ik):
            if accepted is not None:
                self.safety.report(t, "ik_target", "refused",
                                   "target unreachable within the joint limits (IGM)")
            x_ref, v_ref = self._target, np.zeros(3)
            theta_ref = self._theta_ref
        else:
            x_ref, theta_ref = accepted, np.array(ik.theta1)
        # theta_dot = J^-1 p_dot = B^-1 A_r p_dot (eqs 20-21, ERRATA E5)
        if ik is not None and np.any(v_ref):
            w_ff = (np.array(ik.A) @ v_ref) / np.array(ik.B)
        else:
            w_ff = np.zeros(3)
        w_ref = w_ff + self.k_position * (theta_ref - angles)
        ff = (gravity_duty(self.params, x, self.kin, gravity=self.gravity)
              if self.gravity_feedforward else 0.0)
        duty = self.velocity_loop.update(state.counts, w_ref, feedforward=ff)
        w = self.velocity_loop.velocity
        self._target, self._theta_ref = x_ref, theta_ref
        self.telemetry = {
            "x_ref": x_ref, "v_ref": v_ref, "x_est": x, "theta_ref": theta_ref,
            "w_ref": w_ref, "theta1_dot_est": w,
        }
        return duty, w

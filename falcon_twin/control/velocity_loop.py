"""Per-motor joint-velocity loop from encoder counts (thesis 6.3, Fig 20).

Fig 20's blocks, in order: ``encodersToAngles`` (counts -> joint angle through the encoder
resolution and the cable ratio), a discrete derivative (angle -> joint velocity), and one PID per
motor from the velocity error to the PWM duty.

At 1 kHz one encoder count is a large velocity step (about 2.5 rad/s at the joint for the
320-count disk), so the raw difference is filtered: the derivative is taken over a window of
``window`` samples and passed through a first-order low-pass of time constant ``tau``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from falcon_twin.backends.base import State
from falcon_twin.control.controller import Controller, PlatformEstimator, gravity_vector
from falcon_twin.control.drive import back_emf_duty, torque_to_duty
from falcon_twin.control.pid import PID
from falcon_twin.control.safety import SafetyLayer
from falcon_twin.dynamics import GRAVITY
from falcon_twin.params import FalconParams

__all__ = [
    "counts_to_angle",
    "angle_to_counts",
    "VelocityEstimator",
    "VelocityLoop",
    "VelocityController",
]


def counts_to_angle(params: FalconParams, counts, zero_angle=0.0) -> np.ndarray:
    """``encodersToAngles`` of Fig 20: joint angle, rad, ``(..., 3)``.

    ``theta1 = zero_angle + counts / counts_per_radian`` with
    ``counts_per_radian = counts_per_turn * cable_ratio / (2 pi)`` (Fig 20: one slit per
    ``2 pi / counts_per_turn`` of the motor, the motor turning ``cable_ratio`` times per joint
    turn).
    """
    return np.asarray(zero_angle, dtype=float) + np.asarray(counts, dtype=float) / (
        params.counts_per_radian
    )  # Fig 20, encodersToAngles


def angle_to_counts(params: FalconParams, theta1, zero_angle=0.0) -> np.ndarray:
    """Inverse of :func:`counts_to_angle`, rounded down to whole counts."""
    return np.floor((np.asarray(theta1) - zero_angle) * params.counts_per_radian).astype(int)


class VelocityEstimator:
    """Joint velocity from encoder counts: windowed backward difference plus a low-pass.

    ``w_raw_k = (theta_k - theta_{k-window}) / (window dt)`` (Fig 20, discrete derivative), then
    ``w_k = w_{k-1} + dt/(tau+dt) (w_raw_k - w_{k-1})`` (backward-Euler first-order filter).
    The estimate lags the true velocity by about ``(window - 1) dt / 2 + tau``.
    """

    def __init__(self, params: FalconParams, dt: float, *, window: int = 4, tau: float = 0.005):
        if not (isinstance(window, int | np.integer) and window >= 1):
            raise ValueError(f"window must be a positive integer, got {window!r}")
        if not (np.isfinite(tau) and tau >= 0):
            raise ValueError(f"tau must be non-negative, got {tau!r}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        self.params = params
        self.dt = float(dt)
        self.window = int(window)
        self.tau = float(tau)
        self.reset()

    @property
    def delay(self) -> float:
        """Approximate group delay of the estimate, s."""
        return 0.5 * (self.window - 1) * self.dt + self.tau

    def reset(self) -> None:
        # ring buffer of the last window + 1 angles; _meta = (how many, newest's row), shared
        # with the compiled falcon_twin.control.kernels.estimator_update
        self._history = np.zeros((self.window + 1, 3))
        self._meta = np.array([0, -1], dtype=np.int64)
        self.velocity = np.zeros(3)

    def update(self, counts) -> np.ndarray:
        """Feed this period's counts ``(3,)``; returns the joint-velocity estimate, rad/s."""
        theta = counts_to_angle(self.params, counts)
        size = len(self._history)
        head = (int(self._meta[1]) + 1) % size
        self._history[head] = theta
        self._meta[:] = min(int(self._meta[0]) + 1, size), head
        k = int(self._meta[0]) - 1
        if k == 0:
            return self.velocity.copy()
        oldest = self._history[(head - k) % size]
        raw = (theta - oldest) / (k * self.dt)  # Fig 20, discrete derivative
        alpha = self.dt / (self.tau + self.dt)
        self.velocity[:] = self.velocity + alpha * (raw - self.velocity)  # first-order low-pass
        return self.velocity.copy()


class VelocityLoop:
    """Fig 20: joint-velocity references -> PID per motor -> PWM duty, from encoder counts.

    The PID acts on the estimated velocity; an optional back-EMF feed-forward
    ``k_t n w_ref / V`` (the duty that holds the reference speed with no load) takes the
    steady part off the integrator.

    Parameters
    ----------
    params : the robot (encoder, cable ratio, motor).
    dt : control period, s.
    kp, ki, kd : PID gains, duty per rad/s (``ki`` per second, ``kd`` times seconds); the
        defaults are :func:`falcon_twin.control.design.design_pid` for the original preset at
        1 ms (phase margin 60 deg, gain margin 19 dB); design your own for other robots.
    estimator : a :class:`VelocityEstimator` (default window 4, tau 5 ms).
    back_emf_feedforward : add ``k_t n w_ref / V`` to the output.
    duty_limit : the PID's output limit (the safety layer applies its own).
    """

    def __init__(
        self,
        params: FalconParams,
        dt: float,
        *,
        kp=0.058,
        ki=0.83,
        kd=0.0,
        estimator: VelocityEstimator | None = None,
        back_emf_feedforward: bool = True,
        duty_limit: float = 1.0,
        anti_windup="clamp",
    ) -> None:
        self.params = params
        self.dt = float(dt)
        self.estimator = estimator or VelocityEstimator(params, dt)
        self.back_emf_feedforward = bool(back_emf_feedforward)
        self.pid = PID(
            kp, ki, kd, dt=dt, n=3, output_limits=(-duty_limit, duty_limit),
            anti_windup=anti_windup, derivative_filter=self.estimator.tau,
        )

    def reset(self) -> None:
        self.estimator.reset()
        self.pid.reset()

    def update(self, counts, velocity_ref, feedforward=0.0) -> np.ndarray:
        """Duty ``(3,)`` for this period from the counts and the references (rad/s).
        ``feedforward`` is an extra duty (for example gravity compensation)."""
        w = self.estimator.update(counts)
        ff = np.asarray(feedforward, dtype=float)
        if self.back_emf_feedforward:
            ff = ff + back_emf_duty(self.params, velocity_ref)
        return self.pid.update(velocity_ref, w, feedforward=ff)

    @property
    def velocity(self) -> np.ndarray:
        """The latest velocity estimate, rad/s."""
        return self.estimator.velocity.copy()


class VelocityController(Controller):
    """Joint-velocity references ``w_ref(t)`` (rad/s, ``(3,)``) tracked by a
    :class:`VelocityLoop`, optionally with the gravity feed-forward duty at the measured pose
    (eq 42 through the drive model), through the safety layer. A test-signal controller for
    steps and sweeps, and the host-side twin of the board's velocity loops (Fig 20).
    ``gravity``: the gravity vector (3,) m/s^2 of the base frame the feed-forward holds
    (default :data:`falcon_twin.dynamics.GRAVITY`)."""

    def __init__(
        self,
        params: FalconParams,
        dt: float,
        reference: Callable[[float], np.ndarray],
        *,
        loop: VelocityLoop | None = None,
        gravity_feedforward: bool = True,
        gravity=GRAVITY,
        safety=None,
    ) -> None:
        super().__init__()
        self.params = params
        self.dt = float(dt)
        self.reference = reference
        self.loop = loop or VelocityLoop(params, dt)
        self.gravity_feedforward = bool(gravity_feedforward)
        self.gravity = gravity_vector(gravity)
        self.safety = safety or SafetyLayer(params)
        self.platform = PlatformEstimator(params)

    def start(self, state: State) -> None:
        self.loop.reset()

    def law(self, t, state, angles, x, w):
        w_ref = np.broadcast_to(np.asarray(self.reference(t), dtype=float), (3,))
        ff = 0.0
        if self.gravity_feedforward:
            G = self.platform.kin.gravity(x, self.gravity)  # eq 42
            if G is not None:
                ff = torque_to_duty(self.params, G, np.zeros(3))  # eq 42 through thesis 5.2
        duty = self.loop.update(state.counts, w_ref, feedforward=ff)
        w = self.loop.velocity
        self.telemetry = {"w_ref": w_ref.copy(), "theta1_dot_est": w, "x_est": x}
        return duty, w

"""The co-manipulation controller: virtual-fixture forces rendered by the haptic pipeline.

Per control period, from the backend's :class:`~falcon_twin.backends.base.State` only:

1. ``x`` by forward geometry of the measured angles (warm-started), ``x_dot = J theta1_dot``
   (eq 21) from the encoder velocity estimate;
2. ``F = sum`` of the active :mod:`~falcon_twin.guidance.fixtures` laws: the guidance field
   while no hold is engaged, the hold while it is, forbidden-region walls always;
3. ``tau = J^T F`` (eq 21, ERRATA E5) plus gravity compensation ``G(theta)`` (eq 42,
   :func:`falcon_twin.dynamics.gravity`) plus friction compensation (the drive's viscous
   ``n^2 c_d theta1_dot`` and dry ``n f_c tanh(theta1_dot / w_s)``, thesis 5.2 / ERRATA
   dynamics); the compensation is clipped to the torque limit and the fixture torque scaled as
   a whole into the remaining headroom, so the rendered force keeps its direction;
4. PWM by the inverse drive model (:func:`falcon_twin.control.drive.torque_to_duty`, thesis 5.2),
   then through :class:`~falcon_twin.control.safety.SafetyLayer`.

With ``fast=True`` (the default) steps 1, 3 and 4 run through the compiled kernels of
:mod:`falcon_twin.control.kernels` (the fixture laws stay plain Python); the plain code stays
the reference, which ``tests/test_control_fast.py`` compares with it period by period.

The plan's current target changes only when the caller calls :meth:`GuidanceController.advance`
(the perforation event: a foot pedal or the biopsy gun's trigger on the real system), so the same
controller runs on the serial backend.
"""

from __future__ import annotations

import numpy as np

from falcon_twin import dynamics, kinematics
from falcon_twin.backends.base import Command, State
from falcon_twin.control import drive, kernels
from falcon_twin.control.controller import Controller, PlatformEstimator, gravity_vector
from falcon_twin.control.safety import SafetyLayer
from falcon_twin.control.velocity_loop import VelocityEstimator
from falcon_twin.guidance.fixtures import (
    ForbiddenWalls,
    ForceLaw,
    GuidanceField,
    HoldAtTarget,
)
from falcon_twin.params import FalconParams
from falcon_twin.pointkin import PointKinematics

__all__ = ["GuidanceController", "friction_torque", "force_capacity"]


def friction_torque(params: FalconParams, theta1_dot, *, smoothing: float = 0.5) -> np.ndarray:
    """Joint friction of the drive (N m): viscous ``n^2 c_d w`` plus dry ``n f_c tanh(w/w_s)``
    (ERRATA dynamics: damping through ``n^2``, dry friction through ``n``); ``smoothing`` is
    ``w_s`` in rad/s (the encoder velocity is too coarse for a sign function)."""
    w = np.asarray(theta1_dot, dtype=float)
    n = params.cable_ratio
    return n**2 * params.c_d * w + n * params.coulomb_friction * np.tanh(w / smoothing)


def _headroom(tau_comp: np.ndarray, tau_fix: np.ndarray, limit: float) -> float:
    """Largest ``s`` in [0, 1] with ``|tau_comp + s tau_fix| <= limit`` on every joint: the
    fixture torque is scaled as a whole, so the rendered force keeps its direction (clipping
    joint by joint would turn a wall's push sideways)."""
    s = 1.0
    for c, f in zip(tau_comp, tau_fix, strict=True):
        if f > 0:
            s = min(s, (limit - c) / f)
        elif f < 0:
            s = min(s, (-limit - c) / f)
    return float(min(max(s, 0.0), 1.0))


def force_capacity(params: FalconParams, xyz, *, torque_limit: float | None = None,
                   gravity_compensation: bool = True, gravity=dynamics.GRAVITY) -> float:
    """The largest Cartesian force (N) the motors can render at ``xyz`` in every direction:
    with ``tau = J^T F`` (eq 21) and ``|tau_i| <= limit - |G_i|`` (eq 42 held first), a unit
    direction ``u`` allows ``min_i (limit - |G_i|) / |J_i . u|``, whose worst case over ``u`` is
    ``min_i (limit - |G_i|) / |J_i|`` with ``J_i`` the i-th column of J. A fixture (a wall,
    a hold) cannot resist an operator push beyond it. ``gravity``: the gravity vector (3,)
    m/s^2 of the base frame."""
    lim = drive.torque_limit(params) if torque_limit is None else float(torque_limit)
    J = kinematics.jacobian(params, xyz=np.asarray(xyz, dtype=float))
    G = (np.abs(dynamics.gravity(params, xyz=xyz, gravity=gravity)) if gravity_compensation
         else np.zeros(3))
    return float(np.min((lim - G) / np.linalg.norm(J, axis=0)))


class GuidanceController(Controller):
    """Renders virtual fixtures along a list of targets. After an emergency stop the laws go on
    (their telemetry is recorded) while the safety layer holds the motors off.

    Parameters
    ----------
    params, dt : the robot and the control period (s).
    targets : ``(n, 3)`` m, the plan's positions in order.
    guidance : the field toward the current target (None for none).
    hold : the lock at the target (None for none); while engaged it replaces ``guidance``.
    walls : forbidden-region walls (None for none), always active.
    gravity_compensation, friction_compensation : the compensations of step 3; the latter is
        a gain in [0, 1] on :func:`friction_torque` (0 disables it).
    gravity : the gravity vector (3,) m/s^2 of the base frame that the compensation holds
        (default :data:`falcon_twin.dynamics.GRAVITY`; the model's when built with another).
    torque_limit : N m per joint (default the driver's current limit).
    safety : the safety layer (default: default limits, no workspace fixture).
    estimator : joint-velocity estimator from the counts.
    observer : a :class:`~falcon_twin.control.direction_observer.DirectionObserver` for
        single-channel encoders: its angles and rates replace ``state.theta1`` and the count
        velocity (as in :class:`~falcon_twin.control.haptic.HapticController`).
    fast : the compiled path where it applies (no observer, the package's estimator, a
        sphere, box or no safety fixture); False: the plain reference code every period.
    """

    log_reference = "target"  # the current target is the reference of a run log
    idle_when_stopped = False

    def __init__(
        self,
        params: FalconParams,
        dt: float,
        targets,
        *,
        guidance: GuidanceField | None = None,
        hold: HoldAtTarget | None = None,
        walls: ForbiddenWalls | None = None,
        gravity_compensation: bool = True,
        friction_compensation: float = 0.8,
        gravity=dynamics.GRAVITY,
        torque_limit: float | None = None,
        safety: SafetyLayer | None = None,
        estimator: VelocityEstimator | None = None,
        observer=None,
        fast: bool = True,
    ) -> None:
        super().__init__()
        t = np.asarray(targets, dtype=float)
        if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0 or not np.all(np.isfinite(t)):
            raise ValueError(f"targets must be a non-empty finite (n, 3) array, got shape "
                             f"{t.shape}")
        if not 0.0 <= friction_compensation <= 1.0:
            raise ValueError(f"friction_compensation must lie in [0, 1], got "
                             f"{friction_compensation!r}")
        self.params = params
        self.dt = float(dt)
        self.targets = t
        self.guidance = guidance
        self.hold = hold
        self.walls = walls
        self.gravity_compensation = bool(gravity_compensation)
        self.friction_compensation = float(friction_compensation)
        self.gravity = gravity_vector(gravity)
        lim = drive.torque_limit(params)
        self.torque_limit = lim if torque_limit is None else min(float(torque_limit), lim)
        self.safety = safety or SafetyLayer(params)
        self.estimator = estimator or VelocityEstimator(params, dt)
        self.observer = observer
        self.platform = PlatformEstimator(params)
        self.kin = PointKinematics(params)
        self.index = 0
        self._x = self.platform.xyz.copy()
        self.fast = bool(fast)

    @property
    def laws(self) -> list[ForceLaw]:
        return [f for f in (self.guidance, self.hold, self.walls) if f is not None]

    @property
    def finished(self) -> bool:
        return self.index >= len(self.targets)

    @property
    def target(self) -> np.ndarray | None:
        """The current target (m), None after the last one."""
        return None if self.finished else self.targets[self.index]

    def start(self, state: State) -> None:
        self._x = self.platform.xyz.copy()
        for law in self.laws:
            law.reset()
        self.index = 0
        self._set_target()
        self._fast = (self.fast and self.observer is None
                      and type(self.estimator) is VelocityEstimator
                      and self.safety.packed() is not None)
        if self._fast:
            p = self.params
            self._K = kernels.pack_kinematics(p)
            self._D = kernels.pack_drive(p)
            self._C = np.array([self.torque_limit, float(self.gravity_compensation),
                                self.friction_compensation, p.c_d, p.coulomb_friction, 0.5,
                                *self.gravity])
            self._cpr = float(p.counts_per_radian)
            self._row = np.zeros(10)

    def _set_target(self) -> None:
        for law in (self.guidance, self.hold):
            if law is None:
                continue
            if self.finished:
                law.reset()
            else:
                law.set_target(self.target, self._x)

    def advance(self) -> None:
        """The current target was perforated: move on to the next one."""
        if not self.finished:
            self.index += 1
            self._set_target()

    def _forces(self, x, v) -> tuple[np.ndarray, np.ndarray]:
        """Step 2: the fixture force toward the target (the hold while engaged, else the
        guidance field) and the walls' force, N."""
        F_target = np.zeros(3)
        if self.hold is not None:
            F_target = self.hold.force(x, v, self.dt)  # zero unless engaged
        if (self.hold is None or not self.hold.engaged) and self.guidance is not None:
            F_target = self.guidance.force(x, v, self.dt)
        F_wall = self.walls.force(x, v, self.dt) if self.walls is not None else np.zeros(3)
        return F_target, F_wall

    def _torques(self, x, J, w, F) -> tuple[np.ndarray, float]:
        """Step 3: compensation plus the fixture torque scaled into the headroom; returns
        ``(tau, scale)``."""
        tau_comp = np.zeros(3)
        if self.gravity_compensation:
            G = self.kin.gravity(x, self.gravity)  # eq 42 (ERRATA), the fast dynamics.gravity
            tau_comp = tau_comp + (G if G is not None else
                                   dynamics.gravity(self.params, xyz=x, gravity=self.gravity))
        if self.friction_compensation > 0:
            tau_comp = tau_comp + self.friction_compensation * friction_torque(self.params, w)
        tau_comp = np.clip(tau_comp, -self.torque_limit, self.torque_limit)
        tau_fix = J.T @ F  # tau = J^T F (eq 21, ERRATA E5)
        scale = _headroom(tau_comp, tau_fix, self.torque_limit)
        return tau_comp + scale * tau_fix, scale

    def law(self, t, state, angles, x, w):
        """Steps 2 to 4 before the safety layer: the fixture forces, the torques with the
        compensations, the duty (the plain path)."""
        self._x = x
        J = self.platform.jacobian
        v = J @ w  # eq 21
        F_target, F_wall = self._forces(x, v)
        F = F_target + F_wall
        tau, scale = self._torques(x, J, w, F)
        duty = drive.torque_to_duty(self.params, tau, w)  # thesis 5.2, inverted
        self._telemetry(x, v, F, F_target, F_wall, tau, scale * F)
        return duty, w

    def _telemetry(self, x, v, F, F_target, F_wall, tau, rendered) -> None:
        target = self.target if not self.finished else np.full(3, np.nan)
        self.telemetry = {
            "x_est": x, "v_est": v, "target": target,
            "force": F, "force_target": F_target, "force_wall": F_wall, "tau": tau,
            "force_rendered": rendered,
            "index": np.asarray(self.index),
            "hold_engaged": np.asarray(bool(self.hold is not None and self.hold.engaged)),
        }

    def _update_fast(self, state: State) -> Command:
        """:meth:`update` with steps 1, 3 and 4 through the compiled kernels."""
        t = state.time - self._t0
        est = self.estimator
        kernels.estimator_update(est._history, est._meta, est.velocity, state.counts,
                                 self._cpr, est.dt, est.tau)
        w = est.velocity.copy()
        platform = self.platform
        ok = platform.update_fast(np.asarray(state.theta1, dtype=float))
        x = platform.xyz.copy()
        self._x = x
        J = platform.jacobian
        v = J @ w  # eq 21
        F_target, F_wall = self._forces(x, v)
        F = F_target + F_wall
        row = self._row
        status = kernels.guidance_act(self._K, self._D, self.safety.packed(), self._C, x, J, w,
                                      F, ok, row)
        if status == 3:  # the fast gravity is unreachable here: the plain torques
            tau, scale = self._torques(x, J, w, F)
            duty = drive.torque_to_duty(self.params, tau, w)
            rendered = scale * F
            status = 1
        else:
            tau, rendered, duty = row[0:3].copy(), row[3:6].copy(), row[6:9].copy()
        if status == 1 or self.safety.estopped:  # the plain layer decides and reports
            duty = self.safety.duty(duty, w, xyz=x if ok else np.full(3, np.nan),
                                    jacobian=J.copy(), time=t)
        else:
            self.safety.passed()
        self._telemetry(x, v, F, F_target, F_wall, tau, rendered)
        return Command.pwm(duty)

"""Direction observer for single-channel encoders: which way each counted edge went.

The thesis prototype reads one optical channel per encoder disk (thesis 5.4) and counts every
rising edge in the direction the firmware last commanded (5.5, latched until the motor rests).
Under gravity a leg often moves against its command (it sags while the controller pushes up,
it is back-driven by the other legs), and then every edge is counted the wrong way. The count
change per telemetry frame still tells *how many* edges passed; this observer decides *which
way*, from the dynamic model, and fuses the model's prediction with the quantised measurement.

Per frame (``dt`` from the backend's clock), vectorised over the three motors:

1. **Predict** joint angle and rate with the dynamic model in the actuated joints,
   ``M(theta) theta_ddot + C(theta, theta_dot) theta_dot + G(theta) = tau`` (eq 39; ``M`` eq 40,
   ``C`` eq 41, ``G`` eq 42, :mod:`falcon_twin.dynamics`), driven by the torque of the PWM duty
   the board applied through the DC motor law (thesis 5.2, :func:`falcon_twin.motor.joint_torque`:
   back-EMF, winding resistance, current limit, cable ratio) and braked by the drive's dry
   friction (``n f_c`` at the joint, applied as a bounded velocity impulse, so the model sticks
   when the net torque is below it).
2. **Count**: ``n = |dc|`` edges came in the frame (``dc`` the board's count change; its sign is
   the board's latched direction, which may be wrong and is ignored).
3. **Decide** the direction of those edges. The wheel reads high on the first half of each slot
   pitch ``P``: turning forward, rising edges lie on ``F_k = O + k P``; turning backward, on
   ``B_k = O + (k + 1/2) P``. From any position the next counted edge lies at the nearest
   ``B`` below (``lo``) or the nearest ``F`` above (``hi``). ``n`` forward edges need the motion
   to reach ``hi + (n - 1) P``, ``n`` backward ones ``lo - (n - 1) P``: the direction whose
   target the predicted motion misses by less wins; when the model predicts no motion (inside
   the dry-friction band), the sign of the net driving torque ``tau - C theta_dot - G`` (the
   predicted acceleration without friction) decides.
4. **Fuse**: after an edge the angle is that edge's position, exactly (within the frame's
   travel); without one it stays within ``[lo, hi]``. The model's angle is clamped to that set,
   and the clamp (the innovation) corrects the model's rate with gain ``velocity_gain``
   (an alpha-beta filter whose position step is the projection on the measured set).
   ``n >= 2`` edges one way span at least ``n - 1`` pitches, so the rate is raised to at least
   ``(n - 1) P / dt`` in their direction (``rate_bound``): the arm leaves the board's homing
   falling at about 4 rad/s, which the model, started at rest, would otherwise learn only
   over some ten frames.
5. **Re-anchor** on the homing sensors when the backend reports them (status bits
   ``0x0010 << i``, active at or below the switching angle): a sensor that switched puts the
   angle at its switching angle, the known absolute angle of homing (count zero); a steady
   level bounds the angle from one side. At :meth:`reset` (after the board's homing, which
   runs toward negative angles and ends with the homed legs' output at zero) the edges counted
   since an active sensor switched are taken as having gone on downward, whatever sign the
   board's latch gave them.

The edge lattice's origin ``O`` is ``anchor + slot_phase * P``, ``anchor`` the angle of count
zero (``State.theta1 - counts / counts_per_radian``, where the homing sensors switch on a board).
Homing toward negative angles zeroes the count on a backward edge, so the default
``slot_phase = 0.5`` puts ``B`` on the anchor; an error in it biases the angle by less than a
pitch (2.5 mrad at the joint for 320 slots and the 7.72 cable ratio).

Everything is SI: radians at the joint, seconds, N m.
"""

from __future__ import annotations

import numpy as np

from falcon_twin import dynamics, kinematics, motor
from falcon_twin.backends.base import State
from falcon_twin.params import FalconParams
from falcon_twin.pointkin import PointKinematics
from falcon_twin.protocol import pwm_duty

__all__ = ["DirectionObserver", "applied_duty", "SENSOR_BITS"]

#: status bits of the homing sensors in the board's telemetry (protocol STATUS_SENSOR0..2)
SENSOR_BITS = (0x0010, 0x0020, 0x0040)


def applied_duty(state: State) -> np.ndarray | None:
    """Duty ``(3,)`` in [-1, 1] the drive applied, as the backend reports it: the board's
    output ``extra["pwm"]`` (after its direction latch, in ``+-255``, through analogWrite's
    ``(k + 1) / 256`` fast-PWM duty), a simulator's ``extra["duty"]``, else a PWM command in
    force; None when none is known (an on-board velocity loop that does not report it)."""
    pwm = state.extra.get("pwm")
    if pwm is not None:
        return pwm_duty(np.asarray(pwm, dtype=float))
    duty = state.extra.get("duty")
    if duty is not None:
        return np.asarray(duty, dtype=float)
    if state.command is not None and state.command.mode == "pwm":
        return np.asarray(state.command.value, dtype=float)
    return None


class DirectionObserver:
    """Joint angles from single-channel counts; see the module docstring.

    Parameters
    ----------
    params : the robot the model believes in (geometry, masses, drive, encoder).
    slot_phase : forward rising edges at ``anchor + (k + slot_phase) P``, in pitches.
    velocity_gain : share of each position correction (per frame) fed to the rate, in [0, 1].
    substeps : model integration steps per frame.
    home_sensors : use the homing-sensor status bits when the backend reports them.
    gravity : gravity vector of the base frame (m/s^2), as in :mod:`falcon_twin.dynamics`.
    refresh : rad; ``M``, ``G`` and ``C`` are re-evaluated when the angles moved this far.
    rest_rate : rad/s; below it the model's rate does not decide an edge's direction.
    rate_bound : raise the rate to the edges' lower bound ``(n - 1) P / dt`` (step 4).

    Notes
    -----
    After :meth:`update`: ``theta1`` (3,) rad, ``theta1_dot`` (3,) rad/s, ``counts`` (3,) the
    signed edge count as the observer assigned it, ``edges`` (3,) the edges of the last frame
    and ``direction`` (3,) the sign given to them (0 without edges).
    """

    def __init__(self, params: FalconParams, *, slot_phase: float = 0.5,
                 velocity_gain: float = 0.1, substeps: int = 2, home_sensors: bool = True,
                 gravity=dynamics.GRAVITY, refresh: float = 0.002,
                 rest_rate: float = 0.02, rate_bound: bool = True) -> None:
        if not 0.0 <= slot_phase < 1.0:
            raise ValueError(f"slot_phase must be in [0, 1) pitches, got {slot_phase!r}")
        if not 0.0 <= velocity_gain <= 1.0:
            raise ValueError(f"velocity_gain must be in [0, 1], got {velocity_gain!r}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        if not refresh > 0:
            raise ValueError(f"refresh must be a positive angle in rad, got {refresh!r}")
        self.params = params
        self.slot_phase = float(slot_phase)
        self.velocity_gain = float(velocity_gain)
        self.substeps = substeps
        self.home_sensors = bool(home_sensors)
        self.gravity = tuple(float(g) for g in gravity)
        self.refresh = float(refresh)
        self.rest_rate = float(rest_rate)
        self.rate_bound = bool(rate_bound)
        self.pitch = 1.0 / params.counts_per_radian  # rad at the joint per slot
        self.friction = motor.joint_frictionloss(params)  # n f_c, N m at the joint
        self._kin = PointKinematics(params)
        self.reset_done = False

    # -- lattice ---------------------------------------------------------------------------
    def _bracket(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Next counted edge below (a ``B``) and above (an ``F``) of exact angles ``theta``."""
        u = (theta - self.origin) / self.pitch  # pitches from the lattice origin
        hi = self.origin + np.floor(u + 1.0) * self.pitch  # smallest F_k > theta
        lo = self.origin + (np.ceil(u - 0.5) - 0.5) * self.pitch  # largest B_k < theta
        return lo, hi

    # -- model -----------------------------------------------------------------------------
    def _terms(self) -> None:
        """``M`` (eq 40), ``G`` (eq 42) and ``C theta_dot`` (eq 41) at the current estimate."""
        res = self._kin.track(self.theta1, self._xyz)
        if res is not None:
            self._xyz = res[0]
        p = self._xyz
        self._M = dynamics.mass_matrix(self.params, xyz=p)  # eq 40
        self._Minv = np.linalg.inv(self._M)
        self._G = dynamics.gravity(self.params, xyz=p, gravity=self.gravity)  # eq 42
        C = dynamics.coriolis(self.params, theta1_dot=self.theta1_dot, xyz=p)  # eq 41
        self._Cw = C @ self.theta1_dot
        self._theta_terms = self.theta1.copy()

    def _predict(self, duty: np.ndarray, dt: float):
        """Integrates eq 39 over ``dt``; returns (theta, rate, angle range (lo, hi) swept,
        net driving torque without friction)."""
        if np.max(np.abs(self.theta1 - self._theta_terms)) > self.refresh:
            self._terms()
        h = dt / self.substeps
        th, w = self.theta1.copy(), self.theta1_dot.copy()
        lo, hi = th.copy(), th.copy()
        impulse = h * self.friction / np.diag(self._M)  # largest rate change dry friction gives
        net = np.zeros(3)
        for _ in range(self.substeps):
            tau = motor.joint_torque(self.params, duty, w)  # thesis 5.2 through the cable
            # C theta_dot: the damping part (eq 41, c_d I) at the current rate, the rest cached
            cw = self._Cw + dynamics.joint_damping(self.params) * (w - self.theta1_dot)
            net = tau - cw - self._G  # eq 39: M theta_ddot = tau - C theta_dot - G
            w_free = w + h * (self._Minv @ net)
            w = np.sign(w_free) * np.maximum(np.abs(w_free) - impulse, 0.0)  # dry friction
            th = th + h * w
            lo, hi = np.minimum(lo, th), np.maximum(hi, th)
        return th, w, lo, hi, net

    # -- public ----------------------------------------------------------------------------
    def reset(self, state: State) -> np.ndarray:
        """Start from a state at rest (after homing); returns the angles (3,) rad."""
        counts = np.asarray(state.counts, dtype=np.int64)
        self.anchor = np.asarray(state.theta1, dtype=float) - counts * self.pitch
        self.origin = self.anchor + self.slot_phase * self.pitch
        self.theta1 = np.asarray(state.theta1, dtype=float).copy()
        self.theta1_dot = np.zeros(3)
        self.counts = counts.copy()
        self.edges = np.zeros(3, dtype=np.int64)
        self.direction = np.zeros(3, dtype=np.int64)
        self._board_counts = counts.copy()
        self._time = float(state.time)
        self._duty = np.zeros(3)
        self._sensor = self._sensors(state)
        if self._sensor is not None:  # a sensor's level bounds the angle from one side
            # homing runs toward negative angles and ends with the homed legs' output at zero:
            # the edges counted since a sensor switched on went on down, whatever their sign
            below = self._sensor
            self.theta1[below] = (self.anchor[below]
                                  - (np.abs(counts[below]) + 0.25) * self.pitch)
            above = ~self._sensor & (self.theta1 <= self.anchor)
            self.theta1[above] = self.anchor[above] + 0.25 * self.pitch
        self.lo, self.hi = self._bracket(self.theta1)
        self._xyz = self._kin_guess()
        self._terms()
        self.reset_done = True
        return self.theta1.copy()

    def _kin_guess(self) -> np.ndarray:
        return kinematics.forward(self.params, self.theta1).xyz

    def _sensors(self, state: State) -> np.ndarray | None:
        bits = state.extra.get("status_bits")
        if not self.home_sensors or bits is None:
            return None
        return np.array([bool(int(bits) & b) for b in SENSOR_BITS])

    def update(self, state: State) -> np.ndarray:
        """One telemetry frame; returns the joint angles (3,) rad."""
        if not self.reset_done:
            raise RuntimeError("DirectionObserver.update before reset(state)")
        dt = float(state.time) - self._time
        counts = np.asarray(state.counts, dtype=np.int64)
        n = np.abs(counts - self._board_counts)
        self._board_counts = counts.copy()
        self._time = float(state.time)
        duty = applied_duty(state)
        duty = self._duty if duty is None else np.asarray(duty, dtype=float)
        # the duty reported now took over at the board's last tick: average over the frame
        u = 0.5 * (self._duty + duty)
        self._duty = duty
        if dt <= 0:
            return self.theta1.copy()
        th, w, swept_lo, swept_hi, net = self._predict(u, dt)
        P = self.pitch
        # 3. direction of the n edges: which target does the predicted motion miss by less
        need_f = self.hi + (n - 1) * P
        need_b = self.lo - (n - 1) * P
        miss_f = np.maximum(need_f - swept_hi, 0.0)
        miss_b = np.maximum(swept_lo - need_b, 0.0)
        v = 0.5 * (w + self.theta1_dot)  # the model's mean rate over the frame
        s = np.where(miss_f < miss_b, 1, -1)  # nearest target: the last resort
        s = np.where(net > 0, 1, np.where(net < 0, -1, s))  # at rest: the acceleration's sign
        s = np.where(np.abs(v) > self.rest_rate, np.sign(v), s)  # moving: its direction
        s = np.where(n > 0, s, 0).astype(np.int64)
        # 4. the measured set: an edge's position, or the bracket
        edge = np.where(s > 0, need_f, need_b)
        lo_new, hi_new = self._bracket(edge + s * 1e-9 * P)
        moved = n > 0
        lo = np.where(moved, lo_new, self.lo)
        hi = np.where(moved, hi_new, self.hi)
        # after an edge the angle is within the frame's travel past it
        travel = np.maximum(np.abs(w) * dt, 0.25 * P)
        set_lo = np.where(moved, np.where(s > 0, edge, edge - travel), lo)
        set_hi = np.where(moved, np.where(s > 0, edge + travel, edge), hi)
        # 5. homing sensors: a switch is the switching angle; a level bounds one side
        sensor = self._sensors(state)
        if sensor is not None and self._sensor is not None:
            switched = sensor != self._sensor
            a = self.anchor
            set_lo = np.where(switched, np.where(sensor, a - travel, a), set_lo)
            set_hi = np.where(switched, np.where(sensor, a, a + travel), set_hi)
            set_hi = np.where(sensor & ~switched, np.minimum(set_hi, a), set_hi)
            set_lo = np.where(~sensor & ~switched, np.maximum(set_lo, a), set_lo)
            bad = set_lo > set_hi  # the counts contradict the sensor: the sensor wins
            set_lo = np.where(bad & sensor, a - travel, set_lo)
            set_hi = np.where(bad & sensor, a, set_hi)
            set_lo = np.where(bad & ~sensor, a, set_lo)
            set_hi = np.where(bad & ~sensor, a + travel, set_hi)
            anchor = switched | bad
            if np.any(anchor):
                mid = np.clip(th, set_lo, set_hi)
                blo, bhi = self._bracket(mid)
                lo = np.where(anchor, blo, lo)
                hi = np.where(anchor, bhi, hi)
            self._sensor = sensor
        elif sensor is not None:
            self._sensor = sensor
        fused = np.clip(th, set_lo, set_hi)
        w = w + self.velocity_gain * (fused - th) / dt  # alpha-beta: the innovation feeds the rate
        if self.rate_bound:  # n edges one way span (n - 1) pitches: |rate| >= (n - 1) P / dt
            floor = np.where(n >= 2, (n - 1) * P / dt, 0.0)
            w = np.where((s != 0) & (s * w < floor), s * floor, w)
        self.theta1, self.theta1_dot = fused, w
        self.lo, self.hi = lo, hi
        self.counts = self.counts + s * n
        self.edges, self.direction = n, s
        return self.theta1.copy()

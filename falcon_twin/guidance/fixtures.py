"""Haptic virtual fixtures as Cartesian force laws on the platform.

Each law maps the measured platform position ``x`` (m) and velocity ``v`` (m/s), both ``(3,)``
in the base frame, to a force ``F`` (N, ``(3,)``) with ``|F| <= force_limit``. The
:class:`~falcon_twin.guidance.controller.GuidanceController` sums the active laws, maps the sum
to joint torques with ``tau = J^T F`` (eq 21, ERRATA E5), adds gravity and friction
compensation, and passes the PWM through the control package's safety layer. The laws never
touch a backend: they see numbers, so the same fixture runs on the simulator and the hardware.

========================  ========================================================================
law                       force
========================  ========================================================================
:class:`Transparent`      none (the controller's gravity and friction compensation only)
:class:`GuidanceField`    ``k (e.d) d + k_perp (e - (e.d) d) + k_i int e - b v``, ``e = x* - x``,
                          ``d`` the unit direction of the straight path from the start to the
                          target ``x*``; the integral acts only within ``capture_radius``
:class:`ForbiddenWalls`   per region, ``(k (delta - s - T v_in) - b v_in) n`` with ``s`` the
                          signed distance to the region, ``n`` its outward normal,
                          ``v_in = min(v.n, 0)``, ``delta`` the wall thickness, ``T`` a lookahead
:class:`HoldAtTarget`     once reached (within ``capture_radius`` for ``capture_time``):
                          ``k (x* - x) + k_i int (x* - x) - b v``; released when the holding force
                          (the estimate of the operator's push, there being no force sensor)
                          exceeds ``release_force`` for ``release_time``
========================  ========================================================================

Forbidden regions are :mod:`falcon_twin.regions` (``Sphere``, ``Box``, ``HalfSpace``, the shapes
the safety layer's fixture also takes), each with ``signed_distance(x)`` (m; negative inside the
region) and ``normal(x)`` (unit, pointing out of the region).
"""

from __future__ import annotations

import abc
import math

import numpy as np

from falcon_twin.regions import Region, finite_point, norm

__all__ = [
    "ForceLaw",
    "Transparent",
    "GuidanceField",
    "ForbiddenWalls",
    "HoldAtTarget",
    "cap",
]


def cap(F: np.ndarray, limit: float) -> np.ndarray:
    """``F`` scaled down to norm ``limit`` when longer (direction kept)."""
    n = norm(F)
    return F * (limit / n) if n > limit else F


def _positive(name: str, value: float, *, zero_ok: bool = False) -> float:
    value = float(value)
    ok = math.isfinite(value) and (value >= 0 if zero_ok else value > 0)
    if not ok:
        raise ValueError(f"{name} must be {'non-negative' if zero_ok else 'positive'}, "
                         f"got {value!r}")
    return value


class ForceLaw(abc.ABC):
    """A Cartesian force law; :meth:`force` is called once per control period."""

    force_limit: float = math.inf

    def reset(self) -> None:  # noqa: B027 (stateless laws keep the default)
        """Forget all internal state (integrators, engagement)."""

    def set_target(self, target: np.ndarray, start: np.ndarray) -> None:  # noqa: B027
        """The current plan target (m) and where the platform was when it became current."""

    @abc.abstractmethod
    def force(self, x: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
        """``F (3,)`` N from the measured position ``x`` (m) and velocity ``v`` (m/s)."""


class Transparent(ForceLaw):
    """No fixture force: the operator moves the probe against the robot's residual dynamics
    only (the controller's gravity and friction compensation stay on)."""

    force_limit = 0.0

    def force(self, x, v, dt):
        return np.zeros(3)


class GuidanceField(ForceLaw):
    """A force field pulling the platform toward the current target along the straight path
    from where the target became current.

    Parameters
    ----------
    stiffness : N/m along the path (toward the target).
    path_stiffness : N/m across the path (toward the line); default ``stiffness``.
    damping : N s/m on the platform velocity.
    integral : N/(m s), integral of the error within ``capture_radius`` of the target (removes
        the steady error a constant operator push leaves); 0 disables it.
    capture_radius : m, where the integral acts; it is reset outside.
    force_limit : N, cap on ``|F|``.
    """

    def __init__(self, *, stiffness: float = 3000.0, path_stiffness: float | None = None,
                 damping: float = 15.0, integral: float = 2.0e4, capture_radius: float = 0.003,
                 force_limit: float = 6.0) -> None:
        self.stiffness = _positive("stiffness", stiffness)
        self.path_stiffness = (self.stiffness if path_stiffness is None
                               else _positive("path_stiffness", path_stiffness))
        self.damping = _positive("damping", damping, zero_ok=True)
        self.integral = _positive("integral", integral, zero_ok=True)
        self.capture_radius = _positive("capture_radius", capture_radius)
        self.force_limit = _positive("force_limit", force_limit)
        self.target: np.ndarray | None = None
        self.direction: np.ndarray | None = None
        self._int = np.zeros(3)

    def reset(self) -> None:
        self.target = None
        self.direction = None
        self._int = np.zeros(3)

    def set_target(self, target, start) -> None:
        self.target = finite_point("target", target)
        d = self.target - finite_point("start", start)
        n = float(norm(d))
        self.direction = d / n if n > 1e-6 else None
        self._int = np.zeros(3)

    def force(self, x, v, dt):
        if self.target is None:
            return np.zeros(3)
        e = self.target - x
        if self.direction is None:
            e_along, e_perp = e, np.zeros(3)
        else:
            e_along = (e @ self.direction) * self.direction
            e_perp = e - e_along
        F = self.stiffness * e_along + self.path_stiffness * e_perp - self.damping * v
        if self.integral > 0:
            if norm(e) <= self.capture_radius:
                self._int = cap(self._int + self.integral * e * dt, 0.5 * self.force_limit)
            else:
                self._int = np.zeros(3)
            F = F + self._int
        return cap(F, self.force_limit)


class ForbiddenWalls(ForceLaw):
    """Stiff walls keeping the probe out of ``regions``.

    The wall is a layer of thickness ``thickness`` (m) outside each region's surface. With
    ``s`` the signed distance to the region, ``n`` its outward normal and ``v_in = min(v.n, 0)``
    the approach speed, the wall acts on the predicted distance ``s + lookahead * v_in`` (a
    fast approach meets the wall earlier, so its energy is absorbed before the region):
    ``F = (stiffness (thickness - s - lookahead v_in) - damping v_in) n`` where that depth is
    positive; no damping when leaving (no sticking). The wall stops the probe before the region
    as long as the operator pushes less than the robot can render
    (:func:`~falcon_twin.guidance.controller.force_capacity`) - no fixture can do more.
    """

    def __init__(self, regions, *, stiffness: float = 4000.0, thickness: float = 0.003,
                 damping: float = 20.0, lookahead: float = 0.03,
                 force_limit: float = 12.0) -> None:
        self.regions = tuple(regions)
        for r in self.regions:
            if not isinstance(r, Region):
                raise ValueError(f"regions must be Region objects, got {r!r}")
        self.stiffness = _positive("stiffness", stiffness)
        self.thickness = _positive("thickness", thickness)
        self.damping = _positive("damping", damping, zero_ok=True)
        self.lookahead = _positive("lookahead", lookahead, zero_ok=True)
        self.force_limit = _positive("force_limit", force_limit)

    def force(self, x, v, dt):
        F = np.zeros(3)
        for r in self.regions:
            s = r.signed_distance(x)
            if s >= self.thickness + self.lookahead * float(norm(v)):
                continue  # cannot reach the layer within the lookahead
            n = r.normal(x)
            v_in = min(float(v @ n), 0.0)  # approach speed (negative), m/s
            depth = self.thickness - (s + self.lookahead * v_in)
            if depth > 0:
                F = F + (self.stiffness * depth - self.damping * v_in) * n
        return cap(F, self.force_limit)

    def clearance(self, x) -> float:
        """Smallest signed distance (m) from ``x`` to any region (negative: inside one)."""
        x = np.asarray(x, dtype=float)
        return min((r.signed_distance(x) for r in self.regions), default=math.inf)


class HoldAtTarget(ForceLaw):
    """Lock at the target once reached; released by an operator push above a threshold (the
    constant reference trajectory is :class:`falcon_twin.control.trajectory.Dwell`).

    Engages when the platform has stayed within ``capture_radius`` of the current target for
    ``capture_time`` (a speed test would need a velocity far cleaner than the encoders give).
    While engaged, ``F = k (x* - x) + k_i int (x* - x) - b v`` holds the anchor. The holding
    force ``k (x* - x) + k_i int`` balances the operator's push in steady state, so it is the
    force estimate (no force sensor on the Falcon): above ``release_force`` for
    ``release_time`` the hold releases, and does not engage again until a new target is set.
    """

    def __init__(self, *, stiffness: float = 3000.0, damping: float = 15.0,
                 integral: float = 3.0e4, capture_radius: float = 0.0015,
                 capture_time: float = 0.1,
                 release_force: float = 5.0,
                 release_time: float = 0.05, force_limit: float = 7.0) -> None:
        self.stiffness = _positive("stiffness", stiffness)
        self.damping = _positive("damping", damping, zero_ok=True)
        self.integral = _positive("integral", integral, zero_ok=True)
        self.capture_radius = _positive("capture_radius", capture_radius)
        self.capture_time = _positive("capture_time", capture_time, zero_ok=True)
        self.force_limit = _positive("force_limit", force_limit)
        self.release_force = _positive("release_force", release_force)
        if not self.release_force < self.force_limit:
            raise ValueError(f"release_force ({release_force!r}) must be below force_limit "
                             f"({force_limit!r}) or the hold can never be released")
        self.release_time = _positive("release_time", release_time, zero_ok=True)
        self.reset()

    def reset(self) -> None:
        self.target: np.ndarray | None = None
        self.anchor: np.ndarray | None = None
        self.engaged = False
        self.spent = False  # released at this target: no re-engagement until a new one
        self.holding_force = np.zeros(3)
        self._int = np.zeros(3)
        self._over = 0.0
        self._near = 0.0

    def set_target(self, target, start) -> None:
        self.target = finite_point("target", target)
        self.spent = False

    def force(self, x, v, dt):
        if not self.engaged:
            near = (self.target is not None and not self.spent
                    and norm(self.target - x) <= self.capture_radius)
            self._near = self._near + dt if near else 0.0
            if near and self._near >= self.capture_time:
                self.engaged = True
                self.anchor = self.target.copy()
                self._int = np.zeros(3)
                self._over = 0.0
            else:
                self.holding_force = np.zeros(3)
                return np.zeros(3)
        e = self.anchor - x
        self._int = cap(self._int + self.integral * e * dt, self.force_limit)
        hold = self.stiffness * e + self._int
        self.holding_force = hold
        if norm(hold) > self.release_force:
            self._over += dt
            if self._over >= self.release_time:
                self.engaged = False
                self.spent = bool(np.array_equal(self.anchor, self.target))
                self.anchor = None
                self._int = np.zeros(3)
                return np.zeros(3)
        else:
            self._over = 0.0
        return cap(hold - self.damping * v, self.force_limit)

"""The safety layer every controller output passes through.

Checks, in the order they are applied to a duty command (:meth:`SafetyLayer.duty`):

1. **Emergency stop**: once latched (by :meth:`SafetyLayer.emergency_stop`, a non-finite
   value, a joint faster than ``estop_velocity`` or the platform beyond the fixture by more than
   ``estop_margin``) every output is zero duty until :meth:`SafetyLayer.reset`.
2. **Joint velocity limit**: a motor faster than ``joint_velocity_limit`` may not be driven
   further in its direction of motion; its torque is cut to zero (the duty that balances the
   back-EMF) or reversed.
3. **Workspace fixture**: a :class:`~falcon_twin.regions.Box` or
   :class:`~falcon_twin.regions.Sphere` (the package's one region geometry, which guidance's
   forbidden regions also use) inside the usable, non-singular workspace
   (:func:`falcon_twin.workspace.usable`). Targets outside are projected onto it
   (``mode="clip"``) or refused (``mode="refuse"``). With the platform at or outside the
   fixture, the part of the commanded Cartesian force ``F = J^-T tau`` (eq 21, ``tau = J^T F``)
   that pushes outwards is removed (clip) or the whole command is replaced by zero torque
   (refuse).
4. **Torque limit** ``|tau| <= torque_limit`` (default: the driver's current limit
   ``n k_t i_max``), through the drive model of :mod:`falcon_twin.control.drive`.
5. **PWM limit** ``|duty| <= duty_limit``.

Every intervention is recorded as a :class:`SafetyEvent` (``events``, ``counts``) and logged
once per episode through the ``logging`` logger ``falcon_twin.safety``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from falcon_twin import workspace
from falcon_twin.control import drive
from falcon_twin.control.kernels import pack_safety
from falcon_twin.params import FalconParams
from falcon_twin.regions import Box, Sphere

__all__ = [
    "SafetyConfig",
    "SafetyEvent",
    "SafetyLayer",
    "check_fixture",
    "default_fixture",
]

LOG = logging.getLogger("falcon_twin.safety")
FixtureMode = Literal["clip", "refuse"]


class SafetyEvent(NamedTuple):
    time: float  # s
    kind: str  # "estop", "velocity", "fixture_target", "fixture_force", "torque", "duty"
    action: str  # "clipped", "refused", "stopped"
    detail: str


Fixture = Box | Sphere


def check_fixture(params: FalconParams, fixture: Fixture) -> None:
    """Raise ``ValueError`` unless the whole fixture surface (and its centre) is usable
    workspace: reachable within the joint limits and away from parallel singularities."""
    pts = fixture.surface_samples()
    ok = workspace.usable(params, pts)
    if not np.all(ok):
        bad = pts[~ok][0] * 1e3
        raise ValueError(
            f"fixture {fixture!r} leaves the usable workspace of {params.name!r}: for example "
            f"({bad[0]:.1f}, {bad[1]:.1f}, {bad[2]:.1f}) mm is unreachable, outside a joint "
            "limit or near a parallel singularity"
        )


def default_fixture(params: FalconParams, *, max_radius: float = 0.1) -> Sphere:
    """The largest sphere about ``workspace.home_position`` (5 mm steps, at most
    ``max_radius``) that passes :func:`check_fixture`."""
    home = workspace.home_position(params)
    best = None
    for r in np.arange(0.005, max_radius + 1e-9, 0.005):
        f = Sphere(home, float(r))
        if not np.all(workspace.usable(params, f.surface_samples())):
            break
        best = f
    if best is None:
        raise ValueError(f"no sphere of radius >= 5 mm about the home point of {params.name!r} "
                         "lies in the usable workspace")
    return best


@dataclass(frozen=True)
class SafetyConfig:
    """Limits of the safety layer; ``None`` torque limit means the driver's current limit."""

    duty_limit: float = 1.0
    torque_limit: float | None = None  # N m at the joint
    joint_velocity_limit: float = 10.0  # rad/s
    estop_velocity: float = 25.0  # rad/s
    fixture: Fixture | None = None
    fixture_mode: FixtureMode = "clip"
    estop_margin: float = 0.015  # m beyond the fixture
    check_fixture: bool = True

    def __post_init__(self):
        if not 0 < self.duty_limit <= 1:
            raise ValueError(f"duty_limit must lie in (0, 1], got {self.duty_limit!r}")
        if self.torque_limit is not None and not self.torque_limit > 0:
            raise ValueError(f"torque_limit must be positive, got {self.torque_limit!r}")
        if not self.joint_velocity_limit > 0:
            raise ValueError(
                f"joint_velocity_limit must be positive, got {self.joint_velocity_limit!r}")
        if not self.estop_velocity >= self.joint_velocity_limit:
            raise ValueError(
                f"estop_velocity must be >= joint_velocity_limit, got {self.estop_velocity!r}")
        if self.fixture is not None and not isinstance(self.fixture, (Box, Sphere)):
            raise ValueError(f"fixture must be a falcon_twin.regions.Box or Sphere (a bounded "
                             f"region), got {self.fixture!r}")
        if self.fixture_mode not in ("clip", "refuse"):
            raise ValueError(f"fixture_mode must be 'clip' or 'refuse', got "
                             f"{self.fixture_mode!r}")
        if not self.estop_margin > 0:
            raise ValueError(f"estop_margin must be positive, got {self.estop_margin!r}")


class SafetyLayer:
    """Applies :class:`SafetyConfig` to targets and to duty commands; see the module docstring.

    ``max_events`` bounds the stored list; ``counts`` keeps the totals per kind.
    """

    def __init__(
        self,
        params: FalconParams,
        config: SafetyConfig | None = None,
        *,
        logger: logging.Logger | None = None,
        max_events: int = 10_000,
    ) -> None:
        self.params = params
        self.config = config or SafetyConfig()
        if self.config.fixture is not None and self.config.check_fixture:
            check_fixture(params, self.config.fixture)
        self.torque_limit = (
            drive.torque_limit(params) if self.config.torque_limit is None
            else min(self.config.torque_limit, drive.torque_limit(params))
        )
        self.logger = logger or LOG
        self.max_events = int(max_events)
        self.events: list[SafetyEvent] = []
        self.counts: dict[str, int] = {}
        self._active: set[str] = set()
        self._seen: set[str] = set()
        self.estopped = False
        self.estop_reason = ""

    # -- bookkeeping --------------------------------------------------------------------------
    def report(self, time: float, kind: str, action: str, detail: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self._seen.add(kind)
        if len(self.events) < self.max_events:
            self.events.append(SafetyEvent(float(time), kind, action, detail))
        if kind not in self._active:
            self._active.add(kind)
            level = logging.ERROR if kind == "estop" else logging.WARNING
            self.logger.log(level, "t=%.4f s safety %s %s: %s", time, kind, action, detail)

    def _end_episodes(self) -> None:
        self._active &= self._seen
        self._seen = set()

    def emergency_stop(self, reason: str = "requested", time: float = 0.0) -> None:
        """Latch the emergency stop: every later output is zero duty until :meth:`reset`."""
        if not self.estopped:
            self.estopped = True
            self.estop_reason = reason
            self.report(time, "estop", "stopped", reason)

    def reset(self) -> None:
        """Release the emergency stop (the events stay recorded)."""
        self.estopped = False
        self.estop_reason = ""
        self._active.discard("estop")

    # -- targets ----------------------------------------------------------------------------
    def target(self, x_ref, time: float = 0.0) -> np.ndarray | None:
        """A Cartesian target through the fixture: itself when inside, its projection onto the
        fixture (clip), or None (refuse: the caller keeps its last accepted target)."""
        x_ref = np.asarray(x_ref, dtype=float)
        fixture = self.config.fixture
        if fixture is None or fixture.contains(x_ref):
            return x_ref
        mm = ", ".join(f"{v * 1e3:.2f}" for v in x_ref)
        if self.config.fixture_mode == "refuse":
            self.report(time, "fixture_target", "refused", f"target ({mm}) mm outside fixture")
            return None
        self.report(time, "fixture_target", "clipped", f"target ({mm}) mm projected on fixture")
        return fixture.project(x_ref)

    # -- outputs ----------------------------------------------------------------------------
    def duty(self, duty, theta1_dot, *, xyz=None, jacobian=None, time: float = 0.0) -> np.ndarray:
        """The duty ``(3,)`` that may be applied, given the measured joint speeds (rad/s) and,
        for the fixture, the measured platform position ``xyz`` (m) and ``jacobian``."""
        try:
            return self._duty(duty, theta1_dot, xyz, jacobian, time)
        finally:
            self._end_episodes()

    def passed(self) -> None:
        """Book a period whose command the compiled pass-through test
        (:func:`falcon_twin.control.kernels.safety_passes`) found untouched: what
        :meth:`duty` does when it changes nothing (the episodes of interventions end)."""
        if self._active or self._seen:
            self._end_episodes()

    def packed(self) -> np.ndarray | None:
        """The constants of :func:`falcon_twin.control.kernels.safety_passes` (None for a
        fixture kind the kernel does not know: then :meth:`duty` decides every period)."""
        if not hasattr(self, "_packed"):
            self._packed = pack_safety(self)
        return self._packed

    def _duty(self, duty, theta1_dot, xyz, J, time) -> np.ndarray:
        cfg = self.config
        duty = np.asarray(duty, dtype=float)
        w = np.asarray(theta1_dot, dtype=float)
        if self.estopped:
            return np.zeros(3)
        if duty.shape != (3,) or not np.all(np.isfinite(duty)) or not np.all(np.isfinite(w)):
            self.emergency_stop(f"non-finite command or state: duty={duty}, w={w}", time)
            return np.zeros(3)
        if np.any(np.abs(w) > cfg.estop_velocity):
            self.emergency_stop(
                f"joint speed {np.abs(w).max():.2f} rad/s > {cfg.estop_velocity} rad/s", time)
            return np.zeros(3)
        if xyz is not None and cfg.fixture is not None:
            xyz = np.asarray(xyz, dtype=float)
            if not np.all(np.isfinite(xyz)):
                self.emergency_stop("platform position unknown (forward geometry failed)", time)
                return np.zeros(3)
            out = float(cfg.fixture.distance_outside(xyz))
            if out > cfg.estop_margin:
                self.emergency_stop(
                    f"platform {out * 1e3:.1f} mm outside the fixture (> "
                    f"{cfg.estop_margin * 1e3:.1f} mm)", time)
                return np.zeros(3)
        tau = drive.duty_to_torque(self.params, duty, w)
        changed = False
        # 2. joint velocity limit: no torque along the motion of a joint beyond the limit.
        fast = (np.abs(w) > cfg.joint_velocity_limit) & (tau * w > 0)
        if np.any(fast):
            tau = np.where(fast, 0.0, tau)
            changed = True
            self.report(time, "velocity", "clipped",
                        f"joint speed {np.abs(w).max():.2f} rad/s > "
                        f"{cfg.joint_velocity_limit} rad/s")
        # 3. fixture: no force pushing out of the fixture from its boundary or beyond.
        if xyz is not None and cfg.fixture is not None and J is not None:
            normals = cfg.fixture.outward_normals(xyz)
            if len(normals):
                F = np.linalg.solve(np.asarray(J).T, tau)  # tau = J^T F (eq 21)
                outward = normals @ F
                if np.any(outward > 0):
                    if cfg.fixture_mode == "refuse":
                        tau = np.zeros(3)
                        self.report(time, "fixture_force", "refused",
                                    f"command pushes {outward.max():.2f} N out of the fixture")
                    else:
                        for n, f_n in zip(normals, outward, strict=True):
                            if f_n > 0:
                                F = F - (F @ n) * n
                        tau = np.asarray(J).T @ F  # tau = J^T F (eq 21)
                        self.report(time, "fixture_force", "clipped",
                                    f"removed {outward.max():.2f} N pushing out of the fixture")
                    changed = True
        # 4. torque limit
        if np.any(np.abs(tau) > self.torque_limit * (1 + 1e-12)):
            self.report(time, "torque", "clipped",
                        f"|tau| {np.abs(tau).max():.3f} N m > {self.torque_limit:.3f} N m")
            tau = np.clip(tau, -self.torque_limit, self.torque_limit)
            changed = True
        if changed:
            duty = drive.torque_to_duty(self.params, tau, w)
        # 5. PWM limit
        if np.any(np.abs(duty) > cfg.duty_limit):
            self.report(time, "duty", "clipped",
                        f"|duty| {np.abs(duty).max():.3f} > {cfg.duty_limit}")
            duty = np.clip(duty, -cfg.duty_limit, cfg.duty_limit)
        return duty

"""Running a biopsy plan under one guidance mode, and what the run measured.

:func:`make_controller` builds the :class:`~falcon_twin.guidance.controller.GuidanceController`
of a mode:

===============  ==============================================================================
mode             fixtures
===============  ==============================================================================
``transparent``  none: gravity and friction compensation only
``guidance``     :class:`~falcon_twin.guidance.fixtures.GuidanceField` to the current target
``hold``         the guidance field, and :class:`~falcon_twin.guidance.fixtures.HoldAtTarget`
                 at the target once reached (released by the operator's push)
``forbidden``    :class:`~falcon_twin.guidance.fixtures.ForbiddenWalls` around the regions only
===============  ==============================================================================

:func:`run_plan` runs it on an open backend. The perforation events come from a simulated
operator (:class:`~falcon_twin.guidance.operator.SimulatedOperator`, which also pushes the probe
in MuJoCo through :class:`~falcon_twin.guidance.operator.PlatformForce`) or, on hardware, from a
``trigger(state) -> bool`` callable (a foot pedal). The controller uses only the Backend
interface (``read``/``write``/``step``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from falcon_twin.backends.base import Backend, State
from falcon_twin.control.controller import RunData, run
from falcon_twin.control.safety import SafetyLayer
from falcon_twin.guidance.controller import GuidanceController
from falcon_twin.guidance.fixtures import (
    ForbiddenWalls,
    GuidanceField,
    HoldAtTarget,
)
from falcon_twin.guidance.operator import PlatformForce, SimulatedOperator
from falcon_twin.guidance.plan import BiopsyPlan
from falcon_twin.params import FalconParams
from falcon_twin.regions import HalfSpace, Region, Sphere

__all__ = [
    "MODES",
    "REACH_TOLERANCE",
    "FixtureConfig",
    "PlanRun",
    "default_regions",
    "make_controller",
    "run_plan",
]

MODES = ("transparent", "guidance", "hold", "forbidden")
#: m: a perforation farther than this from its target (in the modes that lead to the
#: targets) did not reach it; the guidance field's capture radius, within which it pulls in
REACH_TOLERANCE = 0.003


@dataclass(frozen=True)
class FixtureConfig:
    """Gains of the fixtures (SI); see :mod:`falcon_twin.guidance.fixtures`."""

    guidance_stiffness: float = 3000.0  # N/m along the path
    guidance_path_stiffness: float | None = None  # N/m across the path (default: the above)
    guidance_damping: float = 15.0  # N s/m
    guidance_integral: float = 2.0e4  # N/(m s) within the capture radius
    guidance_capture_radius: float = 0.003  # m
    guidance_force_limit: float = 6.0  # N
    hold_stiffness: float = 3000.0
    hold_damping: float = 15.0
    hold_integral: float = 3.0e4
    hold_capture_radius: float = 0.0015
    hold_capture_time: float = 0.1
    hold_release_force: float = 5.0
    hold_release_time: float = 0.05
    hold_force_limit: float = 7.0
    wall_stiffness: float = 4000.0
    wall_thickness: float = 0.003
    wall_damping: float = 20.0
    wall_lookahead: float = 0.03
    wall_force_limit: float = 12.0
    friction_compensation: float = 0.8

    def guidance(self) -> GuidanceField:
        return GuidanceField(
            stiffness=self.guidance_stiffness, path_stiffness=self.guidance_path_stiffness,
            damping=self.guidance_damping, integral=self.guidance_integral,
            capture_radius=self.guidance_capture_radius, force_limit=self.guidance_force_limit,
        )

    def hold(self) -> HoldAtTarget:
        return HoldAtTarget(
            stiffness=self.hold_stiffness, damping=self.hold_damping,
            integral=self.hold_integral, capture_radius=self.hold_capture_radius,
            capture_time=self.hold_capture_time,
            release_force=self.hold_release_force,
            release_time=self.hold_release_time, force_limit=self.hold_force_limit,
        )

    def walls(self, regions) -> ForbiddenWalls:
        return ForbiddenWalls(
            regions, stiffness=self.wall_stiffness, thickness=self.wall_thickness,
            damping=self.wall_damping, lookahead=self.wall_lookahead,
            force_limit=self.wall_force_limit,
        )


def default_regions(plan: BiopsyPlan, *, depth_margin: float = 0.004,
                    core_offset=(0.0, 0.0, 0.0065), core_radius: float = 0.0025) -> list[Region]:
    """The forbidden regions of the guidance experiment, placed from the plan: an insertion
    depth limit (everything deeper along +z than ``depth_margin`` beyond the deepest target)
    and a ball of radius ``core_radius`` at ``core_offset`` from the centre of the plan's
    bounding box (a stand-in for the urethra: the path from one side of the gland to the other
    must go around it; the offset keeps the robot's home, the template's centre, outside)."""
    pos = plan.positions
    z_max = float(pos[:, 2].max()) + depth_margin
    center = 0.5 * (pos.min(axis=0) + pos.max(axis=0))
    center[1] = float(np.median(pos[:, 1]))
    return [
        HalfSpace(point=(0.0, 0.0, z_max), normal_out=(0.0, 0.0, -1.0)),
        Sphere(center=center + np.asarray(core_offset, dtype=float), radius=core_radius),
    ]


def make_controller(
    params: FalconParams,
    dt: float,
    plan: BiopsyPlan,
    mode: str,
    *,
    fixtures: FixtureConfig | None = None,
    regions: list[Region] | None = None,
    safety: SafetyLayer | None = None,
) -> GuidanceController:
    """The controller of ``mode`` (one of :data:`MODES`) over ``plan``."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    cfg = fixtures or FixtureConfig()
    guidance = cfg.guidance() if mode in ("guidance", "hold") else None
    hold = cfg.hold() if mode == "hold" else None
    walls = None
    if mode == "forbidden":
        walls = cfg.walls(default_regions(plan) if regions is None else regions)
        for t in plan:
            if walls.clearance(t.position) < 0:
                raise ValueError(f"target {t.name!r} at {t.position_mm} lies inside a "
                                 "forbidden region: the plan and the regions contradict")
    return GuidanceController(
        params, dt, plan.positions, guidance=guidance, hold=hold, walls=walls,
        friction_compensation=cfg.friction_compensation, safety=safety,
    )


@dataclass(kw_only=True)
class PlanRun(RunData):
    """One plan under one mode: the run's record (:class:`~falcon_twin.control.RunData`),
    per-perforation results and the plan's figures (SI).

    ``data`` holds one row per control period: ``time`` (s from the start of the run),
    ``x_true`` (sim only, else NaN), ``x_est``, ``target``, ``force`` (the fixture force the
    laws asked for), ``force_rendered`` (after scaling into the torque headroom),
    ``force_operator`` (sim only), ``hold_engaged``, ``index``.
    """

    mode: str
    plan: BiopsyPlan
    perforation_index: np.ndarray  # (k,) int
    perforation_time: np.ndarray  # (k,) s
    perforation_xyz: np.ndarray  # (k, 3) m, true position on a simulator, else the estimate
    reach_time: np.ndarray  # (k,) s, from the start of the reach to the perforation
    completed: bool = False
    safety_counts: dict = field(default_factory=dict)
    regions: list[Region] = field(default_factory=list)
    #: ``(k, 3)`` m, the controller's estimate (forward geometry of the encoders) at each
    #: perforation; ``perforation_xyz`` is the truth where the backend has it
    perforation_est: np.ndarray | None = None
    #: ``{"time_s", "reason"}`` of an emergency stop of the controller's safety layer
    estop: dict | None = None
    #: the encoder mode the backend reported (:func:`~falcon_twin.experiments.common.
    #: encoder_mode`)
    encoder_mode: str | None = None

    @property
    def truth(self) -> bool:
        """True when the backend reported the plant's true position (simulator,
        co-simulation): errors and clearances are then measured on it, else on the
        estimate (hardware)."""
        return bool(np.all(np.isfinite(self.data["x_true"])))

    @property
    def errors(self) -> np.ndarray:
        """``(k, 3)`` m, perforation position minus target."""
        return self.perforation_xyz - self.plan.positions[self.perforation_index]

    @property
    def error_norms(self) -> np.ndarray:
        return np.linalg.norm(self.errors, axis=1)

    def fixture_work(self) -> tuple[float, float]:
        """Work of the rendered fixture force on the probe, J: ``(positive, negative)`` parts
        of ``sum F_k . (x_{k+1} - x_k)`` (positive: the fixture drove the probe)."""
        x = self._x()
        dw = np.einsum("ij,ij->i", self.data["force_rendered"][:-1], np.diff(x, axis=0))
        dw = dw[np.isfinite(dw)]
        return float(dw[dw > 0].sum()), float(dw[dw < 0].sum())

    def _x(self) -> np.ndarray:
        x = self.data["x_true"]
        return x if np.all(np.isfinite(x)) else self.data["x_est"]

    def region_clearance(self) -> float:
        """Smallest signed distance (m) of the probe to any region over the run (negative:
        a region was entered); ``inf`` without regions."""
        if not self.regions:
            return math.inf
        x = self._x()
        return float(min(min(r.signed_distance(p) for p in x) for r in self.regions))

    def metrics(self) -> dict:
        """Targeting error (mm), time per target (s), forces (N), work (J), safety events."""
        err = self.error_norms * 1e3
        pos, neg = self.fixture_work()
        f_op = self.data.get("force_operator")
        peak_op = (float(np.nanmax(np.linalg.norm(f_op, axis=1)))
                   if f_op is not None and np.isfinite(f_op).any() else None)
        clearance = self.region_clearance()
        out = {
            "mode": self.mode,
            "robot": self.params.name,
            "measured_on": "truth" if self.truth else "estimate",
            "encoder_mode": self.encoder_mode,
            "completed": self.completed,
            "perforations": int(len(err)),
            "targets": len(self.plan),
            "error_mean_mm": float(err.mean()) if len(err) else None,
            "error_max_mm": float(err.max()) if len(err) else None,
            "error_per_target_mm": err.tolist(),
            "mean_error_vector_mm": (self.errors.mean(axis=0) * 1e3).tolist() if len(err)
            else None,
            "time_per_target_s": self.reach_time.tolist(),
            "time_per_target_mean_s": float(self.reach_time.mean()) if len(err) else None,
            "peak_operator_force_N": peak_op,
            "peak_fixture_force_N": float(
                np.linalg.norm(self.data["force_rendered"], axis=1).max()),
            "peak_fixture_force_commanded_N": float(
                np.linalg.norm(self.data["force"], axis=1).max()),
            "fixture_work_positive_J": pos,
            "fixture_work_negative_J": neg,
            "region_clearance_mm": None if math.isinf(clearance) else clearance * 1e3,
            "region_entered": bool(clearance < 0),
            "safety_events": dict(self.safety_counts),
            "duration_s": float(self.data["time"][-1] - self.data["time"][0]),
            "wall_time_s": self.wall_time,
        }
        if self.truth and self.perforation_est is not None and len(err):
            est = np.linalg.norm(self.perforation_est - self.perforation_xyz, axis=1) * 1e3
            out["estimate_error_at_perforation_max_mm"] = float(est.max())
        out.update(self.outcome())
        return out

    def outcome(self, reach_tolerance: float = REACH_TOLERANCE) -> dict:
        """``{"status": "ok"}`` or ``{"status": "failed", "reason", "time_s"}``: an emergency
        stop; the plan not completed; in the modes that lead to the targets (``guidance``,
        ``hold``) a perforation farther than ``reach_tolerance`` (m) from its target; in
        ``forbidden`` a region entered. Measured on the truth where the backend has it, else on
        the estimate (:attr:`truth`)."""
        where = "true position" if self.truth else "estimate"
        if self.estop is not None:
            return {"status": "failed", "reason": f"emergency stop: {self.estop['reason']}",
                    "time_s": self.estop["time_s"]}
        if self.mode in ("guidance", "hold") and len(self.perforation_index):
            err = self.error_norms
            bad = np.flatnonzero(err > reach_tolerance)
            if bad.size:
                k = int(bad[0])
                name = self.plan.names[self.perforation_index[k]]
                return {"status": "failed",
                        "reason": f"target {name!r} not reached: perforated {err[k] * 1e3:.1f} "
                                  f"mm from it ({where}; tolerance {reach_tolerance * 1e3:.1f} "
                                  "mm)",
                        "time_s": float(self.perforation_time[k])}
        if self.mode == "forbidden" and self.regions:
            x = self._x()
            depth = np.array([min(r.signed_distance(p) for r in self.regions) for p in x])
            if np.any(depth < 0):
                k = int(np.argmax(depth < 0))
                return {"status": "failed",
                        "reason": f"a forbidden region was entered, by "
                                  f"{-depth.min() * 1e3:.1f} mm ({where})",
                        "time_s": float(self.data["time"][k])}
        if not self.completed:
            return {"status": "failed",
                    "reason": f"the plan was not completed: {len(self.perforation_index)} of "
                              f"{len(self.plan)} targets perforated",
                    "time_s": float(self.data["time"][-1])}
        return {"status": "ok"}


def run_plan(
    backend: Backend,
    controller: GuidanceController,
    plan: BiopsyPlan,
    *,
    operator: SimulatedOperator | None = None,
    trigger: Callable[[State], bool] | None = None,
    max_duration: float | None = None,
    mode: str = "",
    log=None,
    home: bool = True,
    on_period=None,
) -> PlanRun:
    """Run the plan on an open ``backend`` until every target is perforated or
    ``max_duration`` (s; default 8 s per target) has passed.

    With ``operator`` (simulator only) its hand force is applied on the platform each period,
    its perforations are recorded, and the controller moves to the next target when the
    operator does (the firing is over); otherwise ``trigger(state)`` returning True marks a
    perforation at the measured position and moves on at once (a foot pedal). ``log``, a
    :class:`falcon_twin.logs.RunLogWriter`, receives one row per period (reference = the
    current target). ``on_period(state, telemetry)`` is called once per period after it is
    recorded (the live view, :class:`falcon_twin.replay.live.LiveView`); it must not change
    either. The motors are stopped (zero duty) when the run ends or fails.

    The period loop is :func:`falcon_twin.control.run` (no stop at an emergency stop: the run
    goes on with the motors off, and the outcome reports it); the operator, the perforations
    and the end of the plan are its ``on_period`` and ``until``.
    """
    if (operator is None) == (trigger is None):
        raise ValueError("run_plan needs exactly one of operator (simulator) or trigger")
    max_duration = 8.0 * len(plan) if max_duration is None else float(max_duration)
    if not max_duration > 0:
        raise ValueError(f"max_duration must be positive, got {max_duration!r}")
    hand = PlatformForce(backend) if operator is not None else None
    state = backend.home() if home else backend.read()
    if operator is not None:
        if state.platform_xyz is None:
            raise ValueError("the simulated operator needs a simulator backend (State."
                             "platform_xyz is None)")
        operator.reset(state.time, state.platform_xyz)
    events = _Perforations(controller, plan, operator, trigger, hand, state.time,
                           backend.control_period, on_period)
    try:
        rec = run(backend, controller, max_duration, home=False, until=events.finished,
                  on_period=events.period, stop_on_estop=False, log=log)
    finally:
        if hand is not None:
            hand.clear()
    safety = controller.safety
    estop = None
    if safety.estopped:
        when = next((e.time for e in safety.events if e.kind == "estop"), None)
        estop = {"time_s": when, "reason": safety.estop_reason}
    d = rec.data
    n = len(d["time"])
    nan3 = np.full((n, 3), np.nan)
    data = {"time": d["time"] - events.t0, "x_true": d.get("platform_xyz", nan3),
            "x_est": d["x_est"], "target": d["target"], "force": d["force"],
            "force_rendered": d["force_rendered"],
            "force_operator": np.array(events.force_operator).reshape(n, 3),
            "hold_engaged": d["hold_engaged"].astype(float),
            "index": d["index"].astype(float)}
    return PlanRun(
        params=controller.params,
        data=data,
        wall_time=rec.wall_time,
        stop_reason=rec.stop_reason,
        mode=mode,
        plan=plan,
        perforation_index=np.asarray(events.index, dtype=int),
        perforation_time=np.asarray(events.time),
        perforation_xyz=np.asarray(events.xyz).reshape(-1, 3),
        reach_time=np.asarray(events.reach),
        completed=controller.finished,
        safety_counts=dict(controller.safety.counts),
        regions=list(controller.walls.regions) if controller.walls is not None else [],
        perforation_est=np.asarray(events.est).reshape(-1, 3),
        estop=estop,
    )


class _Perforations:
    """The per-period part of :func:`run_plan` (the ``on_period`` and ``until`` of
    :func:`falcon_twin.control.run`): the simulated operator's force on the platform or the
    trigger, the perforations, the advance to the next target, the end of the plan."""

    def __init__(self, controller, plan, operator, trigger, hand, t0, dt, on_period):
        self.controller, self.plan, self.operator, self.trigger = controller, plan, operator, \
            trigger
        self.hand, self.t0, self.dt, self.on_period = hand, t0, dt, on_period
        self.x_prev = None
        self.reach_start = t0
        self.force_operator: list[np.ndarray] = []
        self.index, self.time, self.xyz, self.est, self.reach = [], [], [], [], []

    def period(self, state: State, tel: dict) -> None:
        operator, controller = self.operator, self.controller
        f_op = _NAN3
        event_xyz = None
        if operator is not None:
            if state.platform_xyz is None:
                raise ValueError("the simulated operator needs the true platform position "
                                 "(State.platform_xyz), which only a simulator reports")
            x_hand = np.asarray(state.platform_xyz, dtype=float)
            v_hand = (np.zeros(3) if self.x_prev is None else (x_hand - self.x_prev) / self.dt)
            self.x_prev = x_hand
            f_op, event = operator.update(state.time, x_hand, v_hand, self.dt)
            self.hand.apply(f_op)
            if event is not None:
                event_xyz, self.reach_start = event.position, event.reach_start
        elif self.trigger(state):
            # where the probe is: the plant's truth where the backend has it
            event_xyz = tel["x_est"] if state.platform_xyz is None else state.platform_xyz
        self.force_operator.append(f_op)
        if self.on_period is not None:
            self.on_period(state, tel)
        if event_xyz is not None:
            self.index.append(controller.index)
            self.time.append(state.time - self.t0)
            self.xyz.append(np.asarray(event_xyz, dtype=float))
            self.est.append(np.asarray(tel["x_est"], dtype=float))
            self.reach.append(state.time - self.reach_start)
            self.reach_start = state.time
            if operator is None:
                controller.advance()  # the pedal: done with this target
        while operator is not None and controller.index < min(operator.index, len(self.plan)):
            controller.advance()  # the firing is over: on to the operator's next target

    def finished(self, state: State, tel: dict) -> str | None:
        if self.controller.finished and (self.operator is None or self.operator.done):
            return "plan completed"
        return None


_NAN3 = np.full(3, np.nan)

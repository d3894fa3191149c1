"""The force the robot can render, checked in simulation against the analytic figure.

At a pose the motors hold the platform with a stiff hold fixture (gravity compensated, eq 42)
while an external force on the platform grows slowly along one direction. The robot gives way
when a motor reaches its torque limit: from then on nothing balances the push and the platform
runs off. The force at which the platform has moved ``give_way`` from where it was held is
compared with the analytic capacity in that direction: with ``tau = G - J^T F`` the motor
torque that holds a push ``F`` at rest (eq 21 for ``J^T``, eq 42 for ``G``) and
``|tau_i| <= limit``, a push ``f u`` is held up to

    f_max(u) = min_i (limit + sign(J_i . u) G_i) / |J_i . u|

(``J_i`` the i-th column of J). Its smallest value over all directions is
:func:`~falcon_twin.guidance.controller.force_capacity`, reached along
``u = -sign(G_i) J_i / |J_i|`` of the binding motor ``i``: the weakest direction, the one the
check pushes along by default.

The simulated figure is a little above the analytic one: the ramp keeps growing during the
time the platform takes to travel ``give_way`` (the ramp rate sets that overshoot) and dry
friction in the drive resists too; the masses of the realistic model differ from the analytic
lumped ones by a few grams (the gravity torque ``G`` the limit is shared with).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from tqdm import tqdm

from falcon_twin import dynamics, kinematics, workspace
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import SafetyConfig, SafetyLayer, drive, run
from falcon_twin.data import default_cloud_xyz
from falcon_twin.experiments.results import results_dir, write_index, write_json
from falcon_twin.guidance.controller import GuidanceController
from falcon_twin.guidance.fixtures import HoldAtTarget
from falcon_twin.params import FalconParams

__all__ = [
    "ForcePush",
    "directional_capacity",
    "weakest_direction",
    "push_until_give_way",
    "covered_poses",
    "check_force",
    "format_report",
    "with_payload",
]

#: m the platform may move from where it was held before the robot has "given way"
GIVE_WAY = 1e-3
#: the default tolerance between the simulated and the analytic figure (the issue's 15 %)
TOLERANCE = 0.15


def _gravity_and_jacobian(params: FalconParams, xyz) -> tuple[np.ndarray, np.ndarray]:
    xyz = np.asarray(xyz, dtype=float)
    J = kinematics.jacobian(params, xyz=xyz)  # x_dot = J theta1_dot (eq 21)
    G = dynamics.gravity(params, xyz=xyz)  # eq 42
    return G, J


def directional_capacity(params: FalconParams, xyz, direction, *,
                         torque_limit: float | None = None) -> float:
    """The largest push (N) along ``direction`` the motors hold at rest at ``xyz`` (m):
    ``min_i (limit + sign(J_i . u) G_i) / |J_i . u|`` (module docstring; eq 21 and 42)."""
    u = np.asarray(direction, dtype=float)
    norm = float(np.linalg.norm(u))
    if not (math.isfinite(norm) and norm > 0):
        raise ValueError(f"direction must be a finite non-zero vector, got {u.tolist()}")
    u = u / norm
    lim = drive.torque_limit(params) if torque_limit is None else float(torque_limit)
    G, J = _gravity_and_jacobian(params, xyz)
    proj = J.T @ u  # J_i . u per motor
    with np.errstate(divide="ignore"):
        f = np.where(np.abs(proj) > 1e-12, (lim + np.sign(proj) * G) / np.abs(proj), np.inf)
    return float(f.min())


def weakest_direction(params: FalconParams, xyz, *,
                      torque_limit: float | None = None) -> tuple[np.ndarray, float]:
    """``(u, f)``: the unit direction of the smallest holdable push at ``xyz`` and that push
    (N), ``u = -sign(G_i) J_i / |J_i|`` for the motor ``i`` minimising
    ``(limit - |G_i|) / |J_i|`` (eq 21 and 42)."""
    lim = drive.torque_limit(params) if torque_limit is None else float(torque_limit)
    G, J = _gravity_and_jacobian(params, xyz)
    norms = np.linalg.norm(J, axis=0)
    i = int(np.argmin((lim - np.abs(G)) / norms))
    sign = -1.0 if G[i] > 0 else 1.0
    u = sign * J[:, i] / norms[i]
    return u, float((lim - abs(G[i])) / norms[i])


@dataclass(frozen=True)
class ForcePush:
    """One push at one pose (SI units; ``to_dict`` gives mm and N for the report)."""

    xyz: np.ndarray
    direction: np.ndarray
    analytic_N: float
    give_way_N: float | None  # None: it held up to the largest push tried
    held_N: float  # the largest push the run applied
    failed: str | None = None  # why the run could not measure (an e-stop, a divergence)

    @property
    def ratio(self) -> float | None:
        return None if self.give_way_N is None else self.give_way_N / self.analytic_N

    def to_dict(self) -> dict:
        return {
            "xyz_mm": [round(float(v) * 1e3, 3) for v in self.xyz],
            "direction": [round(float(v), 6) for v in self.direction],
            "analytic_N": round(self.analytic_N, 4),
            "give_way_N": None if self.give_way_N is None else round(self.give_way_N, 4),
            "ratio": None if self.ratio is None else round(self.ratio, 4),
            "held_N": round(self.held_N, 4),
            "failed": self.failed,
        }


def push_until_give_way(params: FalconParams, xyz, direction=None, *, settle: float = 0.3,
                        ramp_time: float = 6.0, overload: float = 1.5,
                        give_way: float = GIVE_WAY, control_period: float = 1e-3,
                        mass_model: str = "realistic", hold_stiffness: float = 500.0,
                        hold_integral: float = 5e3) -> ForcePush:
    """Hold the robot at ``xyz`` (m, a usable pose) on the simulator and push the platform
    along ``direction`` (default :func:`weakest_direction`) with a force growing from 0 to
    ``overload`` times the analytic capacity over ``ramp_time`` s after ``settle`` s; returns
    the push at which the platform has moved ``give_way`` m from where it was held.
    ``hold_stiffness`` (N/m) and ``hold_integral`` (N/(m s)) set the hold fixture."""
    xyz = np.asarray(xyz, dtype=float)
    if direction is None:
        u, _ = weakest_direction(params, xyz)
    else:
        u = np.asarray(direction, dtype=float)
        u = u / np.linalg.norm(u)
    analytic = directional_capacity(params, xyz, u)
    if not (math.isfinite(analytic) and analytic > 0):
        raise ValueError(f"the motors cannot hold the robot at {np.round(xyz * 1e3, 1)} mm "
                         f"(analytic capacity {analytic:.3g} N): gravity alone exceeds them")
    rate = overload * analytic / ramp_time  # N/s
    # a soft hold with integral action: stiff enough to take the push without moving, soft
    # enough that a count of the encoders (up to ~1 mm of platform at poor poses) is a
    # fraction of the capacity, or the hold chatters at the torque limit by itself
    hold = HoldAtTarget(stiffness=hold_stiffness, damping=0.01 * hold_stiffness,
                        integral=hold_integral, capture_time=0.0, capture_radius=0.01,
                        release_force=1e3, force_limit=2e3)
    # no velocity limit or e-stop in the way of the measurement: the run is only simulated
    safety = SafetyLayer(params, SafetyConfig(joint_velocity_limit=1e3, estop_velocity=1e3))
    dt = control_period
    with SimBackend(params, control_period=dt, encoder="quadrature",
                    mass_model=mass_model) as robot:
        ctrl = GuidanceController(params, dt, [xyz], guidance=None, hold=hold, walls=None,
                                  friction_compensation=0.0, safety=safety)

        def push(state, _telemetry):
            f = rate * max(0.0, state.time + dt - settle)
            robot.apply_force(f * u)

        robot.set_pose(xyz)
        try:
            log = run(robot, ctrl, settle + ramp_time, home=False, stop_on_estop=True,
                      on_period=push)
        except Exception as exc:  # a diverged simulation is a result, not a crash
            return ForcePush(xyz, u, analytic, None, 0.0, failed=f"{type(exc).__name__}: {exc}")
    t = np.asarray(log["time"])
    x = np.asarray(log["platform_xyz"])
    force = rate * np.maximum(0.0, t + dt - settle)
    start = int(np.searchsorted(t, settle))
    if getattr(log, "stopped_at", None) is not None:
        return ForcePush(xyz, u, analytic, None, float(force[-1]),
                         failed=f"the safety layer stopped the run at t = {log.stopped_at:.3f} s")
    moved = np.linalg.norm(x[start:] - x[start], axis=1)
    over = np.flatnonzero(moved > give_way)
    if len(over) == 0:
        return ForcePush(xyz, u, analytic, None, float(force[-1]))
    return ForcePush(xyz, u, analytic, float(force[start + over[0]]), float(force[-1]))


def with_payload(params: FalconParams, payload: float) -> FalconParams:
    """``params`` carrying ``payload`` kg more at the platform (``m_c``; eq 37's ``m_p``):
    the TRUS probe's mass as a point load, as the designer counts it."""
    if not (math.isfinite(payload) and payload >= 0):
        raise ValueError(f"payload must be a non-negative mass in kg, got {payload!r}")
    return params if payload == 0 else replace(params, m_c=params.m_c + payload)


def covered_poses(params: FalconParams, n: int, *, cloud_xyz=None,
                  cloud_z: float | None = None, seed: int = 0) -> np.ndarray:
    """``n`` poses (m) drawn from the biopsy cloud (default the synthetic one in the robot base
    frame, shifted by the mounting offset ``cloud_z``, default the robot's ``mount_z``, eq 45)
    that the robot covers: usable within its joint ranges in its working mode."""
    if cloud_xyz is None:
        z = params.mount_z if cloud_z is None else float(cloud_z)
        cloud_xyz = default_cloud_xyz() + np.array([0.0, 0.0, z])  # eq 45
    cloud_xyz = np.asarray(cloud_xyz, dtype=float)
    ok = workspace.usable(params, cloud_xyz)
    if not ok.any():
        raise ValueError(f"the robot {params.name!r} covers none of the cloud's "
                         f"{len(cloud_xyz)} poses")
    pts = cloud_xyz[ok]
    pick = np.random.default_rng(seed).choice(len(pts), size=min(n, len(pts)), replace=False)
    return pts[np.sort(pick)]


def check_force(params: FalconParams, poses, *, tolerance: float = TOLERANCE,
                mass_models=("lumped", "realistic"), progress: bool = False,
                **push_kwargs) -> dict:
    """Push at every pose of ``poses`` ``(k, 3)`` m along its weakest direction, on the
    simulator with each of ``mass_models``. The analytic figure is the lumped model's (thesis
    3.4, eq 42), so the lumped simulation is the check: ``status`` is ``"failed"`` (with
    ``reason``) when one of its pushes could not be measured, held beyond the largest push
    tried, or differs from the analytic figure by more than ``tolerance``. The realistic
    model's pushes are reported beside it: its knee pieces and the rods' upper ends away from
    the knee add gravity torque eq 42 does not have, so it gives way earlier where gravity
    takes much of the torque. ``progress``: a tqdm bar of the pushes on stderr."""
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    out = {"robot": params.name, "tolerance": tolerance, "give_way_mm": GIVE_WAY * 1e3,
           "models": {}}
    reasons = []
    bar = tqdm(total=len(mass_models) * len(poses), desc="force-check", unit="push",
               disable=not progress)
    for mass_model in mass_models:
        pushes = []
        for p in poses:
            pushes.append(push_until_give_way(params, p, mass_model=mass_model, **push_kwargs))
            bar.update()
        ratios = [p.ratio for p in pushes if p.ratio is not None]
        out["models"][mass_model] = {
            "pushes": [p.to_dict() for p in pushes],
            "ratio_min": round(min(ratios), 4) if ratios else None,
            "ratio_max": round(max(ratios), 4) if ratios else None,
        }
        if mass_model != "lumped":
            continue
        for k, p in enumerate(pushes):
            at = f"pose {k} ({', '.join(f'{v * 1e3:.1f}' for v in p.xyz)} mm)"
            if p.failed:
                reasons.append(f"{at}: {p.failed}")
            elif p.give_way_N is None:
                reasons.append(f"{at}: held {p.held_N:.2f} N, "
                               f"{p.held_N / p.analytic_N:.2f} x the analytic "
                               f"{p.analytic_N:.2f} N, without giving way")
            elif abs(p.ratio - 1.0) > tolerance:
                reasons.append(f"{at}: gave way at {p.give_way_N:.2f} N against the analytic "
                               f"{p.analytic_N:.2f} N ({(p.ratio - 1) * 100:+.1f} %, tolerance "
                               f"{tolerance * 100:.0f} %)")
    bar.close()
    if "lumped" not in out["models"]:
        reasons.append("the check needs the lumped mass model (the analytic figure's)")
    out["status"] = "failed" if reasons else "ok"
    if reasons:
        out["reason"] = "; ".join(reasons)
    return out


def format_report(metrics: dict) -> str:
    lines = [f"force check, robot {metrics['robot']}: push along the weakest direction until "
             f"the platform moves {metrics['give_way_mm']:g} mm"]
    for model, m in metrics["models"].items():
        lines.append(f"  {model} model")
        lines.append(f"    {'pose (mm)':<26}{'analytic N':>11}{'sim N':>9}{'sim/analytic':>14}")
        for r in m["pushes"]:
            pose = ", ".join(f"{v:.1f}" for v in r["xyz_mm"])
            sim = "-" if r["give_way_N"] is None else f"{r['give_way_N']:.3f}"
            ratio = "-" if r["ratio"] is None else f"{r['ratio']:.3f}"
            lines.append(f"    {pose:<26}{r['analytic_N']:>11.3f}{sim:>9}{ratio:>14}")
    if metrics["status"] == "failed":
        lines.append(f"FAILED: {metrics['reason']}")
    else:
        m = metrics["models"]["lumped"]
        lines.append(f"ok: on the lumped model every push gave way within "
                     f"{metrics['tolerance'] * 100:.0f} % of the analytic figure (ratios "
                     f"{m['ratio_min']:.3f}-{m['ratio_max']:.3f})")
    return "\n".join(lines)


def run_experiment(params: FalconParams, out=None, *, n_poses: int = 4, seed: int = 0,
                   cloud_z: float | None = None, poses=None, payload: float = 0.0,
                   **kwargs) -> dict:
    """``falcon-twin force-check``: :func:`check_force` at ``n_poses`` covered poses of the
    cloud (or at ``poses`` (k, 3) m), with ``payload`` kg more at the platform
    (:func:`with_payload`); ``metrics.json`` and ``index.html`` in ``out`` (default
    ``results/force_check``)."""
    params = with_payload(params, payload)
    if poses is None:
        if not (isinstance(n_poses, int) and n_poses >= 1):
            raise ValueError(f"n_poses must be a positive whole number, got {n_poses!r}")
        poses = covered_poses(params, n_poses, cloud_z=cloud_z, seed=seed)
    metrics = check_force(params, poses, **kwargs)
    metrics["payload_kg"] = payload
    folder = results_dir(out, "force_check")
    write_json(folder / "metrics.json", metrics)
    write_index(folder, title=f"force check, {params.name}", metrics=metrics)
    return metrics

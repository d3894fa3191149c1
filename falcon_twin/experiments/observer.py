"""The direction observer for single-channel encoders, measured (issue 12, section 2): the runs
behind ``experiments/observer.py``.

On the co-simulation (``backend="hil"``: the firmware ELF in simavr driving the MuJoCo plant
with gravity) or the simulator (``"sim"``), one run per task and variant
(:func:`run_variant`):

- ``hold``: the platform held for ``hold`` s (board time) at the pose of the homing sensors,
  from the end of the board's homing on, under the haptic PID of the ellipse experiment;
- ``ellipse``: the Fig 19 ellipse (thesis 6.2) after its 2 s lead-in, same controller;
- ``guidance``: the guidance plan's first ``targets`` targets (12-core plan, guidance mode)
  with the simulated operator pushing the plant (its hand is the plant's external force);

each with the single-channel build and the board's direction latch alone (the estimate is the
board's count), the same build with :class:`~falcon_twin.control.DirectionObserver` at the
board's latch rest of 30 ms (default), 1 ms and 0 (``rest_time=0``: the board applies a
reversed command after one tick at zero instead of holding it until the motor rests; the
observer decides each edge's direction), and the quadrature build (:data:`VARIANTS`). Each run
returns the estimate error against the plant's truth (platform mm, joint rad) and the tracking
or targeting error; ``failed`` holds the reason of a run that e-stopped or failed
(:func:`format_row` prints it FAILED).
"""

from __future__ import annotations

import time

import numpy as np

from falcon_twin import FalconParams, kinematics
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import (
    DirectionObserver,
    Dwell,
    HapticController,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    run,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.control.gains import FORCE_LIMIT
from falcon_twin.control.gains import HAND_TUNED as GAINS
from falcon_twin.experiments.common import quadrature_encoders
from falcon_twin.experiments.ellipse import LEAD_IN
from falcon_twin.experiments.guidance import _plan_for
from falcon_twin.guidance.operator import OperatorConfig, SimulatedOperator
from falcon_twin.guidance.run import make_controller, run_plan

__all__ = ["CONTROL_PERIOD", "SETTLE", "LOST", "VARIANTS", "TASKS", "make_robot", "run_guidance",
           "run_variant", "format_row"]

CONTROL_PERIOD = 0.002  # s: the board's control tick; at 1 ms its telemetry falls behind
SETTLE = (0.2, 1.0)  # s after the start of a hold: its error is also given from these on
LOST = 10.0  # mm: an estimate this far off the plant's truth is lost (the run FAILED)

#: (label, encoder build, observer, board latch rest time s)
VARIANTS = [
    ("single, latch alone", "single", False, 0.030),
    ("single, observer, rest 30 ms", "single", True, 0.030),
    ("single, observer, rest 1 ms", "single", True, 0.001),
    ("single, observer, rest 0", "single", True, 0.0),
    ("quadrature", "quadrature", False, 0.030),
]
TASKS = ("hold", "ellipse", "guidance")


def make_robot(params: FalconParams, backend: str, encoder: str, rest_time: float):
    """(robot, params of the build) for one variant."""
    if backend == "hil":  # deferred: pyserial, the emulator
        from falcon_twin.backends.emulator import board_params
        from falcon_twin.backends.hil import HilBackend

        p = board_params(params, encoder)
        return HilBackend(p, mode="pwm", control_period=CONTROL_PERIOD, rest_time=rest_time), p
    p = quadrature_encoders(params) if encoder == "quadrature" else params
    return SimBackend(p, encoder=encoder, control_period=CONTROL_PERIOD,
                      direction_latch=encoder == "single", rest_time=rest_time), p


def run_guidance(params: FalconParams, backend: str, encoder: str, observer: bool,
                 rest_time: float, *, targets: int) -> dict:
    """The guidance plan's first ``targets`` targets (guidance mode, the simulated operator
    pushing the plant) with the controller of ``falcon-twin guidance``, the observer's angles
    in place of the board's where asked; figures as :func:`run_variant`."""
    robot, p = make_robot(params, backend, encoder, rest_time)
    plan, regions = _plan_for(p, None, targets)
    wall = time.perf_counter()
    try:
        with robot:
            ctrl = make_controller(p, robot.control_period, plan, "guidance", regions=regions)
            ctrl.observer = DirectionObserver(p) if observer else None
            hand = SimulatedOperator(plan.positions, np.random.default_rng(0), OperatorConfig())
            res = run_plan(robot, ctrl, plan, operator=hand, mode="guidance")
    except Exception as exc:  # a lost link, a diverged plant: reported, not hidden
        return {"failed": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - wall}
    res.regions = list(regions)
    m = res.metrics()
    x_true, x_est = res.data["x_true"], res.data["x_est"]
    est = np.linalg.norm(x_est - x_true, axis=1) * 1e3
    out = {"wall_s": time.perf_counter() - wall, "board_time_s": m["duration_s"],
           "est_max_mm": float(est.max()), "est_rms_mm": float(np.sqrt(np.mean(est**2))),
           "joint_max_rad": float("nan"), "perforations": m["perforations"],
           "targets": m["targets"],
           "target_mean_mm": m["error_mean_mm"] if m["perforations"] else float("nan"),
           "target_max_mm": m["error_max_mm"] if m["perforations"] else float("nan")}
    if m["status"] == "failed":
        when = "" if m.get("time_s") is None else f" at t = {m['time_s']:.2f} s"
        out["failed"] = f"{m['reason']}{when}"
    elif est.max() > LOST:
        k = int(np.argmax(est > LOST))
        out["failed"] = (f"estimate lost: {est[k]:.1f} mm off the plant at t = "
                         f"{res.data['time'][k]:.3f} s")
    return out


def run_variant(task: str, params: FalconParams, backend: str, encoder: str,
                observer: bool, rest_time: float, *, hold: float, periods: float,
                targets: int = 3, gravity_compensation: bool = False) -> dict:
    """One run; returns its figures (``failed`` holds the reason when it did not complete)."""
    if task == "guidance":
        return run_guidance(params, backend, encoder, observer, rest_time, targets=targets)
    robot, p = make_robot(params, backend, encoder, rest_time)
    safety = SafetyLayer(p, SafetyConfig(fixture=default_fixture(p)))
    out: dict = {}
    wall = time.perf_counter()
    try:
        with robot:
            state = robot.home()
            if task == "hold":
                x0 = kinematics.forward(p, state.theta1 - state.counts / p.counts_per_radian).xyz
                traj, duration = Dwell(x0), hold
            else:
                ellipse = thesis_ellipse(p, periods=periods)
                traj = with_lead_in(ellipse, None, LEAD_IN)
                duration = traj.duration
            ctrl = HapticController(
                p, CONTROL_PERIOD, traj, kp=GAINS["kp"], kd=GAINS["kd"], ki=GAINS["ki"],
                force_limit=FORCE_LIMIT, safety=safety,
                gravity_compensation=gravity_compensation,
                observer=DirectionObserver(p) if observer else None)
            log = run(robot, ctrl, duration, home=False)
    except Exception as exc:  # a lost link, a diverged plant: reported, not hidden
        return {"failed": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - wall}
    out["wall_s"] = time.perf_counter() - wall
    t = log["time"] - log["time"][0]
    out["board_time_s"] = float(t[-1])
    x_true, x_est, x_ref = log["platform_xyz"], log["x_est"], log["x_ref"]
    est = np.linalg.norm(x_est - x_true, axis=1) * 1e3
    out["est_max_mm"] = float(est.max())
    out["est_rms_mm"] = float(np.sqrt(np.mean(est**2)))
    out["joint_max_rad"] = float(np.abs(log["theta1_est"] - log["true_theta1"]).max())
    err = np.linalg.norm(x_true - x_ref, axis=1) * 1e3
    if task == "hold":
        out["track_max_mm"] = float(err.max())
        out["track_at_max_s"] = float(t[np.argmax(err)])
        for s in SETTLE:
            sel = t >= s
            out[f"track_after_{s:g}_mm"] = float(err[sel].max()) if sel.any() else float("nan")
    else:
        sel = t >= LEAD_IN
        out["track_rmse_mm"] = (float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any()
                                else float("nan"))
        out["track_max_mm"] = float(err[sel].max()) if sel.any() else float("nan")
    if safety.estopped:
        out["failed"] = f"e-stop at t = {log.stopped_at - log['time'][0]:.3f} s: " \
                        f"{safety.estop_reason}"
    elif est.max() > LOST:
        k = int(np.argmax(est > LOST))
        out["failed"] = f"estimate lost: {est[k]:.1f} mm off the plant at t = {t[k]:.3f} s"
    return out


def format_row(task: str, label: str, r: dict) -> str:
    head = f"  {task:<8} {label:<28}"
    if "est_max_mm" not in r:
        return f"{head} FAILED: {r['failed']}"
    if "failed" in r:  # no tracking or targeting figure as if the run had succeeded
        track = f"{'-':>8} {'-':>8} {'-':>8}"
    elif task == "hold":
        track = (f"{r['track_max_mm']:8.2f} " + " ".join(
            f"{r[f'track_after_{s:g}_mm']:8.2f}" for s in SETTLE))
    elif task == "ellipse":
        track = f"{r['track_rmse_mm']:8.2f} {r['track_max_mm']:8.2f} {'':>8}"
    else:
        track = (f"{r['target_mean_mm']:8.2f} {r['target_max_mm']:8.2f} "
                 f"{r['perforations']:>4}/{r['targets']:<3}")
    row = (f"{head} {r['est_max_mm']:8.2f} {r['est_rms_mm']:7.2f} {r['joint_max_rad']:8.4f} "
           f"{track} {r['board_time_s']:7.1f}")
    if "failed" in r:
        row += f"  FAILED: {r['failed']}"
    return row

"""The direction observer for single-channel encoders, measured (issue 12, section 2).

    .venv/bin/python experiments/observer.py                 # co-simulation (real firmware)
    .venv/bin/python experiments/observer.py --backend sim   # MuJoCo only, faster

On the co-simulation (the firmware ELF in simavr driving the MuJoCo plant with gravity, the
original robot) it runs, under the haptic PID force controller of the ellipse experiment:

- ``hold``: the platform held for ``--hold`` s (board time) at the pose of the homing sensors;
- ``ellipse``: the Fig 19 ellipse (thesis 6.2) after its 2 s lead-in;

each with the single-channel build and the board's direction latch alone (the estimate is the
board's count), the same build with :class:`~falcon_twin.control.DirectionObserver` (once with
the board's latch rest at its default 30 ms, once at its 1 ms minimum), and the quadrature build.
It prints, per run, the estimate error against the plant's truth (platform mm, joint rad) and
the tracking error; a run that e-stopped or failed prints FAILED with the reason, and the
script exits non-zero then.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from falcon_twin import FalconParams, kinematics
from falcon_twin.control import (
    DirectionObserver,
    HapticController,
    Hold,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    run,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.experiments.ellipse import FORCE_LIMIT, GAINS, LEAD_IN

CONTROL_PERIOD = 0.002  # s: the board's control tick; at 1 ms its telemetry falls behind
SETTLE = 1.0  # s after the start of a hold before its "settled" error is taken
LOST = 10.0  # mm: an estimate this far off the plant's truth is lost (the run FAILED)

#: (label, encoder build, observer, board latch rest time s)
VARIANTS = [
    ("single, latch alone", "single", False, 0.030),
    ("single, observer", "single", True, 0.030),
    ("single, observer, rest 1 ms", "single", True, 0.001),
    ("quadrature", "quadrature", False, 0.030),
]


def make_robot(params: FalconParams, backend: str, encoder: str, rest_time: float):
    """(robot, params of the build) for one variant."""
    if backend == "hil":
        from falcon_twin.backends.emulator import board_params
        from falcon_twin.backends.hil import HilBackend

        p = board_params(params, encoder)
        return HilBackend(p, mode="pwm", control_period=CONTROL_PERIOD, rest_time=rest_time), p
    from falcon_twin.backends.sim import SimBackend
    from falcon_twin.experiments.common import quadrature_encoders

    p = quadrature_encoders(params) if encoder == "quadrature" else params
    return SimBackend(p, encoder=encoder, control_period=CONTROL_PERIOD,
                      direction_latch=encoder == "single", rest_time=rest_time), p


def run_variant(task: str, params: FalconParams, backend: str, encoder: str,
                observer: bool, rest_time: float, *, hold: float, periods: float) -> dict:
    """One run; returns its figures (``failed`` holds the reason when it did not complete)."""
    robot, p = make_robot(params, backend, encoder, rest_time)
    safety = SafetyLayer(p, SafetyConfig(fixture=default_fixture(p)))
    out: dict = {}
    wall = time.perf_counter()
    try:
        with robot:
            state = robot.home()
            if task == "hold":
                x0 = kinematics.forward(p, state.theta1 - state.counts / p.counts_per_radian).xyz
                traj, duration = Hold(x0), hold
            else:
                ellipse = thesis_ellipse(p, periods=periods)
                traj = with_lead_in(ellipse, None, LEAD_IN)
                duration = traj.duration
            ctrl = HapticController(
                p, CONTROL_PERIOD, traj, kp=GAINS["kp"], kd=GAINS["kd"], ki=GAINS["ki"],
                force_limit=FORCE_LIMIT, safety=safety,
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
        settled = t >= SETTLE
        out["track_settled_mm"] = float(err[settled].max()) if settled.any() else float("nan")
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
    track = (f"{r['track_max_mm']:8.2f} {r['track_settled_mm']:9.2f}" if task == "hold"
             else f"{r['track_rmse_mm']:8.2f} {r['track_max_mm']:9.2f}")
    row = (f"{head} {r['est_max_mm']:8.2f} {r['est_rms_mm']:7.2f} {r['joint_max_rad']:8.4f} "
           f"{track} {r['board_time_s']:7.1f}")
    if "failed" in r:
        row += f"  FAILED: {r['failed']}"
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=("hil", "sim"), default="hil")
    ap.add_argument("--preset", default="original")
    ap.add_argument("--hold", type=float, default=10.0, help="hold duration, s (board time)")
    ap.add_argument("--periods", type=float, default=1.0, help="ellipse periods")
    ap.add_argument("--tasks", default="hold,ellipse", help="comma list of hold, ellipse")
    args = ap.parse_args(argv)
    params = FalconParams.preset(args.preset)
    tasks = [t for t in args.tasks.split(",") if t]
    for t in tasks:
        if t not in ("hold", "ellipse"):
            ap.error(f"unknown task {t!r}; tasks: hold, ellipse")
    print(f"direction observer, {params.name} robot, backend {args.backend}, haptic PID "
          f"(kp {GAINS['kp']:g} N/m, kd {GAINS['kd']:g} N s/m, ki {GAINS['ki']:g} N/(m s)), "
          f"control period {CONTROL_PERIOD * 1e3:g} ms")
    print("  estimate: |x_est - x_true| max and RMS (mm), joint max |theta_est - theta_true| "
          "(rad);")
    print("  hold: tracking max over the run and after 1 s (mm); ellipse: tracking RMSE and max "
          "after the lead-in (mm)")
    print(f"  {'task':<8} {'run':<28} {'est max':>8} {'rms':>7} {'joint':>8} "
          f"{'track':>8} {'':>9} {'t (s)':>7}")
    failed = False
    results: dict = {}
    for task in tasks:
        for label, encoder, observer, rest in VARIANTS:
            r = run_variant(task, params, args.backend, encoder, observer, rest,
                            hold=args.hold, periods=args.periods)
            results[(task, label)] = r
            failed |= "failed" in r
            print(format_row(task, label, r), flush=True)
    if failed:
        print("FAILED: " + "; ".join(f"{task} {label}" for (task, label), r in results.items()
                                     if "failed" in r))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

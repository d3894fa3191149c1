"""The ellipse experiment of thesis 6.2 / Fig 19 under the haptic force controller of Fig 18.

Reference: ``X* = 40 cos(0.5 t), Y* = 40 sin(0.5 t), Z* = 0.05 sin(0.5 t)`` mm about the
workspace centre (:func:`falcon_twin.control.trajectory.thesis_ellipse`), reached from the
homed pose by a minimum-jerk lead-in that is left out of the metrics.

Cases, in the thesis's order: the original Falcon under the P force controller
``F = K_p (x* - x)`` (Fig 18: no gravity compensation, as through the Falcon's Haptik
interface), then PD and PID (the improvements proposed in 6.2), then the optimized robot (P and
PID). These read the encoder wheels in quadrature (1280 counts per motor turn, the Falcon's own
board; the thesis ran Fig 19 on the unmodified device). A last case runs the original robot's
PID on the thesis prototype's own single-channel encoders (thesis 5.4: rising edges counted in
the commanded direction) with the host's direction observer
(:class:`~falcon_twin.control.DirectionObserver`: the dynamic model decides which way each
counted edge went) and the board's direction latch at rest 0. Without the observer
(``Case(observer=False)``, the latch alone) the arm sagging against an "up" command is counted
the wrong way, the estimate runs off and the safety layer stops the robot within a fraction of
a second (``experiments/observer.py`` measures both).

A case that e-stopped, diverged or lost its estimate (:func:`~falcon_twin.experiments.common.
run_outcome`) has ``status: "failed"``, ``reason`` and ``time_s`` in ``metrics.json`` and no
RMSE or lag; the experiment's ``status`` is ``"failed"`` when any case failed unexpectedly,
and the CLI then exits 1.

Every case reports the RMSE per axis and the lag of
the actual behind the desired motion, found by cross-correlation (``scipy.signal.correlate`` /
``correlation_lags``) of the actual path with the reference extended by a quarter period on
both sides (full windows at every lag, so no bias toward zero), refined by a parabola through
the peak.

On the simulator the metrics use the true platform position; ``estimated`` repeats them on the
position a controller measures (forward geometry of the encoder angles), which is all the
hardware gives.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon_twin.backends.base import BackendError
from falcon_twin.control import (
    DirectionObserver,
    HapticController,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    run,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.control.gains import FORCE_LIMIT, HAND_TUNED
from falcon_twin.experiments.common import (
    encoder_mode,
    failed,
    make_backend,
    quadrature_encoders,
    run_outcome,
    with_encoders,
)
from falcon_twin.experiments.parallel import map_runs
from falcon_twin.experiments.results import results_dir, write_index, write_json
from falcon_twin.params import FalconParams
from falcon_twin.twin.delay import delay_in_window

__all__ = [
    "Case",
    "default_cases",
    "quadrature_encoders",
    "lag_by_cross_correlation",
    "tracking_metrics",
    "run_case",
    "run_experiment",
    "format_report",
    ]

SINGLE_CHANNEL_LIMIT = ("the prototype's single-channel encoders count a sagging arm in the "
                        "commanded direction (thesis 5.4): the estimate runs off")
LEAD_IN = 2.0  # s


@dataclass(frozen=True)
class Case:
    """One run: a robot and a controller."""

    label: str
    preset: str
    kp: float
    kd: float = 0.0
    ki: float = 0.0
    gravity_compensation: bool = False
    #: ``"quadrature"``: the 320-slot wheels read in quadrature, 1280 counts per motor turn, as
    #: on the Falcon's own board (NOTES); ``"preset"``: the encoders of the preset (for the
    #: thesis prototype, one channel with the direction taken from the command, thesis 5.4)
    encoders: str = "quadrature"
    #: why this case is expected to fail (None: it must succeed). An expected failure is still
    #: reported FAILED, but does not fail the experiment; it must not hide a regression, so
    #: only a case that demonstrates a known limit carries one.
    expected_failure: str | None = None
    #: single-channel encoders only: estimate the angles with the host's direction observer
    #: (:class:`~falcon_twin.control.DirectionObserver`) and set the board's direction latch
    #: to rest 0 (a reversed command waits one tick, not until the motor rests); False: the
    #: board's counts as they are (the latch alone)
    observer: bool = False


def default_cases(presets=("original", "optimized"), gains=None, *,
                  single_channel: bool = True, encoders: str = "quadrature") -> list[Case]:
    """P, PD, PID on the first robot; P and PID on the others, all with quadrature encoders
    (:func:`quadrature_encoders`; the thesis ran Fig 19 on the unmodified Falcon). With
    ``single_channel``, one more PID case on the first robot with its preset's encoders (the
    thesis prototype's single-channel disks, thesis 5.4) and the host's direction observer;
    it must succeed like the others. ``encoders="preset"`` runs every case on the presets' own
    encoders instead (no extra case, no observer: the latch alone). The names label the cases;
    :func:`run_experiment` loads presets by name unless it is given ``params``."""
    if encoders not in ("quadrature", "preset"):
        raise ValueError(f"encoders must be 'quadrature' or 'preset', got {encoders!r}")
    g = {**HAND_TUNED, **(gains or {})}
    cases = []
    for k, preset in enumerate(presets):
        cases.append(Case(f"{preset} P", preset, g["kp"], encoders=encoders))
        if k == 0:
            cases.append(Case(f"{preset} PD", preset, g["kp"], kd=g["kd"], encoders=encoders))
        cases.append(Case(f"{preset} PID", preset, g["kp"], kd=g["kd"], ki=g["ki"],
                          encoders=encoders))
    if single_channel and encoders == "quadrature":
        first = presets[0]
        cases.append(Case(f"{first} PID single-channel observer", first, g["kp"], kd=g["kd"],
                          ki=g["ki"], encoders="preset", observer=True))
    return cases


def lag_by_cross_correlation(desired, actual, dt: float) -> float:
    """Delay (s, positive when ``actual`` trails ``desired``) of ``actual`` (``n`` samples)
    behind ``desired`` sampled on the same grid but extended by ``k`` samples on both sides
    (``n + 2k`` samples), so that every lag in ``[-k, k]`` compares full windows: the project's
    delay estimator (:func:`falcon_twin.twin.delay.delay_in_window`, normalised
    cross-correlation, sub-sample parabola)."""
    return delay_in_window(desired, actual, dt)[0]


def tracking_metrics(t, x_ref, x, *, reference, max_lag: float | None = None) -> dict:
    """RMSE per axis (mm), lag per axis (s) by cross-correlation against ``reference``
    (a trajectory, evaluated beyond the window by ``max_lag``, default a quarter period) and
    the RMSE left once the lag is removed (mm)."""
    t = np.asarray(t)
    dt = float(np.median(np.diff(t)))
    period = reference.period
    max_lag = period / 4 if max_lag is None else max_lag
    k = int(round(max_lag / dt))
    t_ext = np.concatenate([t[0] - dt * np.arange(k, 0, -1), t, t[-1] + dt * np.arange(1, k + 1)])
    d_ext, _ = reference(t_ext)
    err = (x - x_ref) * 1e3
    out = {
        "rmse_mm": dict(zip("xyz", np.sqrt(np.mean(err**2, axis=0)), strict=True)),
        "max_error_mm": float(np.max(np.linalg.norm(err, axis=-1))),
        "mean_error_mm": dict(zip("xyz", np.mean(err, axis=0), strict=True)),
    }
    lags = {}
    for i, axis in enumerate("xy"):  # Z* is almost null (0.05 mm): its lag means nothing
        lags[axis] = lag_by_cross_correlation(d_ext[:, i], x[:, i], dt)
    out["lag_s"] = lags
    lag = 0.5 * (lags["x"] + lags["y"])
    out["lag_mean_s"] = lag
    out["phase_lag_deg"] = float(np.degrees(2 * np.pi * lag / period))
    # error once the actual path is shifted back by the lag: what is not delay
    shift = int(round(lag / dt))
    if 0 < shift < len(t) // 2:
        res = (x[shift:, :2] - x_ref[:-shift, :2]) * 1e3
        out["rmse_after_lag_removal_mm"] = dict(
            zip("xy", np.sqrt(np.mean(res**2, axis=0)), strict=True))
    return out


def run_case(
    case: Case,
    params: FalconParams,
    *,
    backend: str = "sim",
    port: str | None = None,
    periods: float = 1.0,
    control_period: float = 1e-3,
    progress: bool = False,
    log_path=None,
    on_backend=None,
    on_period=None,
    **backend_options,
):
    """Run one case; returns ``(log, metrics)`` (``log`` None when the backend failed before
    the run ended). ``metrics["status"]`` is ``"ok"`` or ``"failed"`` (then ``reason`` and
    ``time_s``, and no RMSE or lag: :func:`~falcon_twin.experiments.common.run_outcome`).
    ``log_path``: also write the shared CSV run log (:mod:`falcon_twin.logs`).
    ``on_backend(robot)`` is called with the open backend before the run (to record it);
    ``on_period(state, telemetry)`` once per period (:func:`falcon_twin.control.run`)."""
    params = with_encoders(params, case.encoders, backend)
    observer = None
    if case.observer and not params.encoder_quadrature:
        observer = DirectionObserver(params)
        backend_options = {"rest_time": 0.0, **backend_options}
        if backend == "sim":  # the board's latch, as the firmware runs it
            backend_options.setdefault("direction_latch", True)
    ellipse = thesis_ellipse(params, periods=periods)
    traj = with_lead_in(ellipse, None, LEAD_IN)  # from wherever the robot is after homing
    safety = SafetyLayer(params, SafetyConfig(fixture=default_fixture(params)))
    ctrl = HapticController(
        params, control_period, traj, kp=case.kp, kd=case.kd, ki=case.ki,
        force_limit=FORCE_LIMIT, gravity_compensation=case.gravity_compensation, safety=safety,
        observer=observer,
    )
    metrics: dict = {"case": asdict(case), "params": params.name, "backend": backend}
    try:
        with make_backend(params, backend, port=port, control_period=control_period,
                          **backend_options) as robot:
            metrics["encoder_mode"] = encoder_mode(robot)
            if on_backend is not None:
                on_backend(robot)
            log = run(robot, ctrl, traj.duration, progress=progress, log_path=log_path,
                      log_meta={"experiment": "ellipse", "case": asdict(case),
                                "encoder_mode": metrics["encoder_mode"]},
                      on_period=on_period)
    except (BackendError, RuntimeError) as exc:  # diverged plant, lost link, emulator stop
        metrics.update(failed(f"the backend failed: {exc}"))
        metrics["safety_events"] = dict(safety.counts)
        return None, metrics
    t = log["time"] - log["time"][0]
    sel = t >= LEAD_IN
    centre = ellipse.center
    metrics.update({"wall_time_s": log.wall_time, "steps": int(len(t))})
    metrics["safety_events"] = dict(safety.counts)
    metrics["estopped"] = safety.estopped
    metrics.update(run_outcome(log, safety, after=LEAD_IN))
    if metrics["status"] == "ok" and np.count_nonzero(sel) <= 10:
        metrics.update(failed("the run ended before the ellipse began", float(t[-1])))
    # the ellipse's own clock starts after the lead-in; a failed run has no tracking figures
    if metrics["status"] == "ok":
        x_ref = log["x_ref"][sel]
        te = t[sel] - LEAD_IN
        if "platform_xyz" in log:
            metrics.update(tracking_metrics(te, x_ref, log["platform_xyz"][sel],
                                            reference=ellipse))
        est = tracking_metrics(te, x_ref, log["x_est"][sel], reference=ellipse)
        metrics["estimated"] = {k: est[k] for k in ("rmse_mm", "lag_s", "lag_mean_s")}
        if "platform_xyz" not in log:  # hardware: the estimate is all there is
            metrics.update(est)
    log.data["centre"] = np.broadcast_to(centre, (len(t), 3)).copy()
    return log, metrics


def run_experiment(
    out: str | Path | None = None,
    *,
    cases: list[Case] | None = None,
    params: FalconParams | None = None,
    backend: str = "sim",
    port: str | None = None,
    periods: float = 1.0,
    control_period: float = 1e-3,
    plot: bool = True,
    progress: bool = False,
    live=None,
    workers: int | None = None,
) -> dict:
    """Run the cases (default :func:`default_cases`; with ``params``, P, PD and PID on that
    robot), write ``metrics.json``, per case ``<case>.csv.gz`` (the shared run-log format,
    gzip-compressed: :class:`falcon_twin.logs.RunLog`), the plots and ``index.html`` into
    ``out`` (default ``results/ellipse``); returns the metrics. ``live``: an open
    :class:`falcon_twin.replay.live.LiveView` that shows each case as it runs.
    ``workers``: processes the cases are spread over on the simulator (default one per core;
    1: in turn), with the same results (:func:`falcon_twin.experiments.parallel.map_runs`);
    a live view or another backend runs them in turn. ``progress``: tqdm bars on stderr, of
    the control periods of each case when they run in turn, else of the cases as they
    finish."""
    if cases is None:
        cases = default_cases() if params is None else default_cases((params.name,))
    folder = results_dir(out, "ellipse")
    jobs = [(case, params if params is not None else FalconParams.preset(case.preset),
             dict(backend=backend, port=port, periods=periods, control_period=control_period,
                  progress=progress, log_path=folder / f"{case.label.replace(' ', '_')}.csv.gz"))
            for case in cases]
    if live is not None or backend != "sim":
        workers = 1  # one robot, one view: the cases in turn
    if workers == 1 or len(jobs) == 1:
        outcomes = []
        for case, p, kw in jobs:
            if live is not None:
                live.begin(p, f"{case.label} ({backend})")
            outcomes.append(_case_outcome(case, p, kw, None if live is None else live.update))
    else:  # independent runs over the cores, in the cases' order (:mod:`.parallel`)
        # the direction observer costs about four plain cases: it starts first
        jobs = [(case, p, {**kw, "progress": False}) for case, p, kw in jobs]  # one bar
        with tqdm(total=len(jobs), desc="ellipse", unit="case", disable=not progress) as bar:
            outcomes = map_runs(_case_job, jobs, workers,
                                costs=[4.0 if c.observer else 1.0 for c in cases],
                                on_done=lambda _: bar.update())
    results, curves = [], {}
    for case, (m, curve) in zip(cases, outcomes, strict=True):
        results.append(m)
        if curve is not None:
            curves[case.label] = curve
    metrics = {
        "reference": "X* = 40 cos(0.5 t), Y* = 40 sin(0.5 t), Z* = 0.05 sin(0.5 t) mm about "
                     "the workspace centre (thesis 6.2, Fig 19)",
        "gains": dict(HAND_TUNED), "force_limit_N": FORCE_LIMIT, "lead_in_s": LEAD_IN,
        "backend": backend, "control_period_s": control_period, "periods": periods,
        "cases": results,
    }
    unexpected = [r for r in results
                  if r["status"] == "failed" and r["case"].get("expected_failure") is None]
    metrics["status"] = "failed" if unexpected else "ok"
    if unexpected:
        metrics["failed_cases"] = [r["case"]["label"] for r in unexpected]
    metrics["comparison"] = _comparison(results)
    if plot and curves:
        # deferred: matplotlib
        from falcon_twin.plots.control import plot_tracking, plot_tracking_xy

        failed_runs = {r["case"]["label"]: _failure_text(r) for r in results
                       if r["status"] == "failed" and r["case"]["label"] in curves}
        plot_tracking(curves, folder / "fig19_tracking.png",
                      title="Fig 19: desired (dashed) and actual positions; dotted line: end "
                            "of the lead-in, metrics after it", lead_in=LEAD_IN,
                      failed=failed_runs)
        plot_tracking_xy(curves, folder / "ellipse_xy.png", failed=failed_runs,
                         lead_in=LEAD_IN)
        metrics["plots"] = ["fig19_tracking.png", "ellipse_xy.png"]
    write_json(folder / "metrics.json", metrics)
    write_index(folder, title=f"ellipse (thesis 6.2, Fig 19) on {backend}", metrics=metrics,
                tables={"cases": [_case_row(r) for r in results],
                        "PD and PID against P": [{"comparison": k, **v}
                                                 for k, v in metrics["comparison"].items()]},
                plots=metrics.get("plots", []))
    metrics["folder"] = str(folder)
    return metrics


def _case_outcome(case: Case, params: FalconParams, kw: dict, on_period=None):
    """One case of :func:`run_experiment`: its metrics and its curves ``(t, x_ref - centre,
    x - centre)`` (None when the backend failed)."""
    log, m = run_case(case, params, on_period=on_period, **kw)
    if case.expected_failure is not None:
        m["expected_failure"] = case.expected_failure
    if log is None:
        return m, None
    t = log["time"] - log["time"][0]
    x = log["platform_xyz"] if "platform_xyz" in log else log["x_est"]
    return m, (t, log["x_ref"] - log["centre"], x - log["centre"])


def _case_job(job) -> tuple:
    case, params, kw = job
    return _case_outcome(case, params, kw)


def _failure_text(r: dict) -> str:
    when = "" if r.get("time_s") is None else f" at t = {r['time_s']:.2f} s"
    return f"{r['reason']}{when}" + (" (expected)" if r.get("expected_failure") else "")


def _case_row(r: dict) -> dict:
    """One row of the index page's case table."""
    c = r["case"]
    row = {"case": c["label"], "status": r["status"], "backend": r.get("backend"),
           "encoders": r.get("encoder_mode"), "kp": c["kp"], "kd": c["kd"], "ki": c["ki"]}
    if r["status"] == "failed":
        row["reason"] = _failure_text(r)
        return row
    row.update({"RMSE x [mm]": r["rmse_mm"]["x"], "RMSE y [mm]": r["rmse_mm"]["y"],
                "RMSE z [mm]": r["rmse_mm"]["z"], "lag [ms]": r["lag_mean_s"] * 1e3,
                "phase lag [deg]": r["phase_lag_deg"]})
    if "max_estimate_error_mm" in r:
        row["estimate within [mm]"] = r["max_estimate_error_mm"]
    return row


def _comparison(results: list[dict]) -> dict:
    """Lag and RMSE of PD and PID relative to P on the same robot."""
    by = {(r["params"], r["case"]["label"].split()[-1]): r for r in results
          if r["case"]["encoders"] == "quadrature" and r["status"] == "ok"}
    out = {}
    for (robot, kind), r in by.items():
        base = by.get((robot, "P"))
        if kind == "P" or base is None or "lag_mean_s" not in r:
            continue
        out[f"{robot} {kind} vs P"] = {
            "lag_s": (base["lag_mean_s"], r["lag_mean_s"]),
            "lag_reduction_percent": 100 * (1 - r["lag_mean_s"] / base["lag_mean_s"])
            if base["lag_mean_s"] else None,
            "rmse_xy_mm": (_rmse_xy(base), _rmse_xy(r)),
        }
    return out


def _rmse_xy(r: dict) -> float:
    return float(np.hypot(r["rmse_mm"]["x"], r["rmse_mm"]["y"]))


def format_report(metrics: dict) -> str:
    w = max([16, *(len(r["case"]["label"]) for r in metrics["cases"])])
    lines = ["ellipse (thesis 6.2, Fig 19): RMSE per axis and lag by cross-correlation",
             f"  {'case':<{w}} {'RMSE x':>8} {'y':>7} {'z':>7} mm   {'lag':>7} ms "
             f"{'phase':>7} deg"]
    for r in metrics["cases"]:
        label = r["case"]["label"]
        if r["status"] == "failed":
            when = "" if r.get("time_s") is None else f" at t = {r['time_s']:.3f} s"
            expected = r["case"].get("expected_failure")
            lines.append(f"  {label:<{w}} FAILED{when}: {r['reason']}"
                         + (" (expected)" if expected else ""))
            if "max_estimate_error_mm" in r:
                lines.append(f"  {'':<{w}} (encoder estimate up to "
                             f"{r['max_estimate_error_mm']:.1f} mm off the true position)")
            continue
        e = r["rmse_mm"]
        lines.append(
            f"  {label:<{w}} {e['x']:8.2f} {e['y']:7.2f} {e['z']:7.2f}      "
            f"{r['lag_mean_s'] * 1e3:7.1f}    {r['phase_lag_deg']:7.2f}"
            + (f"  (estimate within {r['max_estimate_error_mm']:.2f} mm of the truth)"
               if "max_estimate_error_mm" in r else ""))
    for k, v in metrics.get("comparison", {}).items():
        red = v["lag_reduction_percent"]
        lines.append(f"  {k}: lag {v['lag_s'][0] * 1e3:.1f} -> {v['lag_s'][1] * 1e3:.1f} ms"
                     + (f" ({red:.0f} % less)" if red is not None else "")
                     + f", RMSE xy {v['rmse_xy_mm'][0]:.2f} -> {v['rmse_xy_mm'][1]:.2f} mm")
    modes = sorted({r.get("encoder_mode", "?") for r in metrics["cases"]})
    lines.append(f"  encoders as the {metrics.get('backend', 'sim')} backend reported them: "
                 + ", ".join(modes))
    if metrics.get("status") == "failed":
        lines.append(f"  FAILED: {', '.join(metrics['failed_cases'])}")
    if "folder" in metrics:
        lines.append(f"  plots and data in {metrics['folder']}/ "
                     "(index.html, fig19_tracking.png, ellipse_xy.png, metrics.json)")
    return "\n".join(lines)


def demo(out: str | Path | None = None, *, progress: bool = False) -> int:
    """The main job (README): the thesis sequence on the simulator, report printed, plots in
    ``out`` (default ``results/ellipse``). Returns 1 when a case failed, else 0."""
    metrics = run_experiment(out, progress=progress)
    print(format_report(metrics))
    return 1 if metrics["status"] == "failed" else 0

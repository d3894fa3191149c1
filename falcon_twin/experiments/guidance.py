"""The guidance experiment: the whole biopsy plan under every guidance mode, on the original and
the optimized robot, with the same simulated operator (same seed: the same bias, scatter and
tremor in every mode, so the modes are compared pair-wise).

Reported per robot and mode (``metrics.json``): targeting error at each perforation (mean, max,
per target, mean error vector), time per target, peak operator (interaction) and fixture
forces, fixture work, clearance to the forbidden regions (measured in every mode, enforced only
in ``forbidden``), safety-layer events. Reference point (quoted in issue 9): a published phantom
study measured 9.0 mm mean targeting error freehand against 1.0 mm with robot guidance; here the
guidance fixture must bring the operator below 1 mm while the transparent mode shows the
operator's own bias.

Encoders: the thesis prototype's single-channel encoders take the direction of rotation from
the commanded sign (thesis 5.4). In co-manipulation the operator moves the motors whatever the
command, so those counts go the wrong way; the experiment therefore runs with quadrature
encoders by default (``encoder="single"`` shows what happens otherwise).

Outputs in the results folder: ``metrics.json``, ``paths_<robot>.png`` (the probe path over the
plan in two projections, one panel per mode), ``errors.png`` (error per target), ``<robot>_<mode>
.npz`` (the series), run logs ``<robot>_<mode>.csv.gz`` in the shared format, gzip-compressed
(:mod:`falcon_twin.logs`; reference = the current target), ``index.html`` (the plots and a
table of the runs) and, with ``replay=True``, a meshcat replay page of the guidance run with
the transparent run as a ghost.
"""

from __future__ import annotations

import dataclasses
import select
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon_twin import workspace
from falcon_twin.backends.sim import SimBackend
from falcon_twin.data import default_cloud_xyz
from falcon_twin.experiments.common import encoder_mode, make_backend
from falcon_twin.experiments.parallel import default_workers, map_runs
from falcon_twin.experiments.results import results_dir, write_index, write_json
from falcon_twin.guidance.controller import force_capacity
from falcon_twin.guidance.operator import OperatorConfig, SimulatedOperator
from falcon_twin.guidance.plan import BiopsyPlan, load_plan, twelve_core, validate_plan
from falcon_twin.guidance.run import (
    MODES,
    FixtureConfig,
    PlanRun,
    default_regions,
    make_controller,
    run_plan,
)
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.params import FalconParams

__all__ = ["REFERENCE", "ENCODERS", "CENTERS", "template_center", "run_one", "run_experiment",
           "run_on_backend", "run_hardware", "backend_params", "hardware_report", "checks",
           "format_report", "enter_pedal", "timed_pedal"]

#: the published phantom-study figures quoted in issue 9 (mean targeting error, mm)
REFERENCE = {"freehand_mm": 9.0, "robot_guidance_mm": 1.0,
             "source": "published phantom study quoted in issue 9"}
ENCODERS = ("quadrature", "single", "auto")


CENTERS = ("home", "cloud")


def template_center(params: FalconParams, center: str = "home", cloud_z: float = 0.1
                    ) -> np.ndarray:
    """Where the 12-core template goes (m): ``"home"``, the robot's home position
    (:func:`falcon_twin.workspace.home_position`), or ``"cloud"``, the centroid of the biopsy
    pose cloud in the robot base frame (:func:`falcon_twin.data.default_cloud_xyz`, the
    SYNTHETIC stand-in unless real data replace it) shifted by the optimisation parameter ``z``
    (eq 45, Fig 9; ERRATA E10: 100 mm)."""
    if center == "home":
        return workspace.home_position(params)
    if center == "cloud":
        return default_cloud_xyz().mean(axis=0) + np.array([0.0, 0.0, cloud_z])  # eq 45
    raise ValueError(f"center must be one of {', '.join(CENTERS)}, got {center!r}")


def _plan_for(params: FalconParams, plan_file: str | Path | None, n_targets: int | None,
              center: str = "home", cloud_z: float = 0.1) -> tuple[BiopsyPlan, list]:
    """The validated plan (its first ``n_targets``) and the forbidden regions of the whole
    plan."""
    plan = (load_plan(plan_file) if plan_file
            else twelve_core(template_center(params, center, cloud_z),
                             name=f"12-core about the {center}"))
    plan = validate_plan(plan, params)
    regions = list(plan.regions) or default_regions(plan)  # the file's own, else the default
    return (plan.subset(n_targets) if n_targets else plan), regions


def run_one(params: FalconParams, plan: BiopsyPlan, mode: str, *, seed: int = 0,
            operator: OperatorConfig | None = None, fixtures: FixtureConfig | None = None,
            encoder: str = "quadrature", log_path: str | Path | None = None,
            regions=None, on_period=None) -> PlanRun:
    """One plan under one mode on the simulator with the simulated operator;
    ``on_period(state, telemetry)`` once per period (:func:`~falcon_twin.guidance.run.
    run_plan`)."""
    if encoder not in ENCODERS:
        raise ValueError(f"encoder must be one of {', '.join(ENCODERS)}, got {encoder!r}")
    regions = default_regions(plan) if regions is None else regions
    with SimBackend(params, encoder=encoder) as backend:
        controller = make_controller(params, backend.control_period, plan, mode,
                                     fixtures=fixtures, regions=regions)
        hand = SimulatedOperator(plan.positions, np.random.default_rng(seed), operator)
        meta = dict(backend="sim", experiment="guidance", mode=mode, plan=plan.name, seed=seed,
                    encoder=encoder, targets_mm=(plan.positions * 1e3).tolist(),
                    fixtures=dataclasses.asdict(fixtures or FixtureConfig()))
        return _run_logged(backend, controller, plan, regions, log_path, meta, operator=hand,
                           mode=mode, on_period=on_period)


def _run_logged(robot, controller, plan: BiopsyPlan, regions, log_path, meta: dict,
                **run_kw) -> PlanRun:
    """:func:`run_plan` on the open ``robot``, with a run log at ``log_path`` (None: none)
    holding ``meta``, the scene and, at the end, the perforations; the result carries the
    robot's encoder mode and the regions."""
    writer = None
    if log_path is not None:
        writer = RunLogWriter(log_path, controller.params, **meta,
                              **_scene_meta(plan, regions, robot))
    try:
        result = run_plan(robot, controller, plan, log=writer, **run_kw)
        if writer is not None:
            writer.add_meta(perforations=_perforations_meta(result))
    finally:
        if writer is not None:
            writer.close()
    result.encoder_mode = encoder_mode(robot)
    result.regions = list(regions)
    return result


def enter_pedal(stream=None):
    """A pedal for the real robot: a perforation is marked when the operator presses Enter
    (a line arrives on ``stream``, default stdin), checked without blocking each period."""
    stream = sys.stdin if stream is None else stream

    def pedal(_state) -> bool:
        ready, _, _ = select.select([stream], [], [], 0.0)
        return bool(ready) and stream.readline() != ""

    return pedal


def timed_pedal(period: float):
    """A pedal pressed every ``period`` seconds of backend time from its first use
    (unattended runs, the emulated board)."""
    if not period > 0:
        raise ValueError(f"pedal period must be positive, got {period!r}")
    start, count = [], [0]

    def pedal(state) -> bool:
        if not start:
            start.append(state.time)
        if state.time - start[0] >= period * (count[0] + 1) - 1e-9:
            count[0] += 1
            return True
        return False

    return pedal


def backend_params(params: FalconParams, backend: str, encoder: str = "auto") -> FalconParams:
    """``params`` with the encoder fields of the firmware build the board runs (serial, hil:
    :func:`falcon_twin.backends.emulator.board_params`; the backends refuse a board whose
    HELLO differs); ``encoder`` ``"quadrature"``, ``"single"`` or ``"auto"`` (as ``params``
    say). The simulator keeps ``params``."""
    if encoder not in ENCODERS:
        raise ValueError(f"encoder must be one of {', '.join(ENCODERS)}, got {encoder!r}")
    if backend == "sim":
        return params
    from falcon_twin.backends.emulator import board_params  # deferred: pyserial

    if encoder == "auto":
        encoder = "quadrature" if params.encoder_quadrature else "single"
    return board_params(params, encoder)


def run_on_backend(params: FalconParams, plan: BiopsyPlan, mode: str, backend: str, *,
                   port: str | None = None, pedal=None, control_period: float | None = None,
                   max_duration: float | None = None, fixtures: FixtureConfig | None = None,
                   regions=None, log_path: str | Path | None = None,
                   operator: OperatorConfig | None = None, seed: int = 0,
                   encoder: str = "auto", on_period=None, **backend_options) -> PlanRun:
    """One plan under one mode on the hardware (``"serial"``, the prototype on ``port``) or the
    emulated board driving the MuJoCo plant (``"hil"``), with the same controller and fixtures
    as on the simulator.

    On ``"hil"`` without a ``pedal`` the simulated operator of the simulator runs (same
    ``operator`` configuration and ``seed``): its hand is the plant's external force
    (:meth:`falcon_twin.backends.hil.HilBackend.apply_force`, ``xfrc_applied`` on the MuJoCo
    platform, as on the simulator), sensing the plant's true position; the firmware and the
    controller see only the encoders. Otherwise the operator is the person at the robot and
    ``pedal(state) -> bool`` marks each perforation (default: Enter on stdin). ``encoder``:
    the firmware build (:func:`backend_params`). ``control_period`` default: 1 ms on the
    co-simulation (as on the simulator), 5 ms over a real USB serial link.
    ``on_period(state, telemetry)`` once per period (:func:`~falcon_twin.guidance.run.
    run_plan`)."""
    params = backend_params(params, backend, encoder)
    regions = default_regions(plan) if regions is None else regions
    simulated = backend == "hil" and pedal is None
    if not simulated and pedal is None:
        pedal = enter_pedal()
    if control_period is None:
        control_period = 1e-3 if backend == "hil" else 5e-3
    with make_backend(params, backend, port=port, control_period=control_period,
                      **backend_options) as robot:
        controller = make_controller(params, robot.control_period, plan, mode,
                                     fixtures=fixtures, regions=regions)
        meta = dict(backend=backend, experiment="guidance", mode=mode, plan=plan.name,
                    encoder_mode=encoder_mode(robot),
                    operator="simulated" if simulated else "person",
                    targets_mm=(plan.positions * 1e3).tolist())
        hand = (SimulatedOperator(plan.positions, np.random.default_rng(seed), operator)
                if simulated else None)
        return _run_logged(robot, controller, plan, regions, log_path, meta, operator=hand,
                           trigger=None if simulated else pedal, mode=mode,
                           max_duration=max_duration, on_period=on_period)


def _run_job(job) -> PlanRun:
    params, plan, mode, kw = job
    return run_one(params, plan, mode, **kw)


def run_experiment(
    robots=("original", "optimized"),
    modes=MODES,
    *,
    plan_file: str | Path | None = None,
    n_targets: int | None = None,
    center: str = "home",
    cloud_z: float = 0.1,
    seed: int = 0,
    operator: OperatorConfig | None = None,
    fixtures: FixtureConfig | None = None,
    encoder: str = "quadrature",
    out: str | Path | None = None,
    run_logs: bool = True,
    replay: bool = False,
    plots: bool = True,
    progress=None,
    live=None,
    workers: int | None = None,
) -> dict:
    """Run every mode on every robot; write the results folder; return the metrics dict.
    ``live``: an open :class:`falcon_twin.replay.live.LiveView` that shows each run.
    ``workers``: processes the runs are spread over (default one per core; 1: in turn), with
    the same results (:func:`falcon_twin.experiments.parallel.map_runs`); a live view runs
    them in turn. ``progress``: a text stream (stderr) for a tqdm bar of the runs, advanced
    as each finishes; None: no bar."""
    for m in modes:
        if m not in MODES:
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {m!r}")
    folder = results_dir(out, "guidance")
    operator = operator or OperatorConfig()
    fixtures = fixtures or FixtureConfig()
    report: dict = {
        "reference": REFERENCE,
        "seed": seed,
        "encoder": encoder,
        "operator": dataclasses.asdict(operator),
        "fixtures": dataclasses.asdict(fixtures),
        "robots": {},
    }
    runs: dict[str, dict[str, PlanRun]] = {}
    jobs, entries = [], {}
    for robot in robots:
        params = FalconParams.resolve(robot)
        plan, regions = _plan_for(params, plan_file, n_targets, center, cloud_z)
        runs[params.name] = {}
        entries[params.name] = {
            "plan": {"name": plan.name, "targets": plan.names,
                     "positions_mm": (plan.positions * 1e3).tolist(),
                     "axes": plan.axes.tolist()},
            "regions": [_region_json(r) for r in regions],
            "force_capacity_N": {
                "min_over_targets": min(force_capacity(params, t.position) for t in plan),
                "note": "largest force the motors render in every direction (tau = J^T F, "
                        "eq 21, after gravity compensation); no fixture resists more",
            },
            "modes": {},
        }
        for mode in modes:
            log_path = folder / f"{params.name}_{mode}.csv.gz" if run_logs else None
            jobs.append((params, plan, mode, dict(seed=seed, operator=operator,
                                                  fixtures=fixtures, encoder=encoder,
                                                  log_path=log_path, regions=regions)))
    if live is not None:
        workers = 1  # one view: the runs in turn
    # one bar of runs (robot x mode), advanced as each finishes; none without ``progress``
    with tqdm(total=len(jobs), desc="guidance", unit="run", file=progress,
              disable=progress is None) as bar:
        if workers == 1 or len(jobs) == 1:
            results = []
            for params, plan, mode, kw in jobs:
                bar.set_postfix_str(f"{params.name} / {mode}")
                if live is not None:
                    live.begin(params, f"{params.name} / {mode} (sim)", targets=plan.positions)
                results.append(run_one(params, plan, mode,
                                       on_period=None if live is None else live.update, **kw))
                bar.update()
        else:  # independent runs over the cores, in the same order (:mod:`..parallel`)
            bar.set_postfix_str(f"{min(len(jobs), workers or default_workers())} processes")
            results = map_runs(_run_job, jobs, workers, on_done=lambda _: bar.update())
    for (params, plan, mode, _), res in zip(jobs, results, strict=True):
        runs[params.name][mode] = res
        entries[params.name]["modes"][mode] = res.metrics()
        np.savez_compressed(folder / f"{params.name}_{mode}.npz", **res.data,
                            perforation_index=res.perforation_index,
                            perforation_xyz=res.perforation_xyz,
                            targets=plan.positions)
    report["robots"].update(entries)
    report["checks"] = checks(report)
    failures = [f"{name} {mode}: {m['reason']}" for name, entry in report["robots"].items()
                for mode, m in entry["modes"].items() if m["status"] == "failed"]
    report["status"] = "failed" if failures else "ok"
    report["failures"] = failures
    if plots:
        from falcon_twin.guidance.plots import plot_errors, plot_paths  # deferred: matplotlib

        for name, by_mode in runs.items():
            plot_paths(by_mode, folder / f"paths_{name}.png")
        plot_errors(runs, folder / "errors.png", reference=REFERENCE)
    if replay and run_logs:
        report["replays"] = _replays(folder, runs)
    write_json(folder / "metrics.json", report)
    write_index(folder, title="guidance: biopsy plan under each guidance mode",
                metrics={k: v for k, v in report.items() if k != "reference"},
                tables={"runs": [{"robot": name, "mode": mode, **m}
                                 for name, entry in report["robots"].items()
                                 for mode, m in entry["modes"].items()]},
                plots=[f"paths_{name}.png" for name in runs] + ["errors.png"] if plots else [])
    report["folder"] = str(folder)
    return report


def _scene_meta(plan: BiopsyPlan, regions, backend) -> dict:
    """Run-log metadata the replay draws: the targets with their probe axes, the forbidden
    regions (:func:`_region_json`, mm) and whether the model carried the TRUS probe."""
    return {"targets": {"names": plan.names, "positions_mm": (plan.positions * 1e3).tolist(),
                        "axes": plan.axes.tolist()},
            "regions": [_region_json(r) for r in regions],
            "probe": bool(getattr(backend, "probe", False))}


def _perforations_meta(run: PlanRun) -> dict:
    """The perforations of a run (written after its rows): where (mm; the truth on a
    simulator, else the estimate), when (s from the run's start) and at which target."""
    return {"positions_mm": (run.perforation_xyz * 1e3).tolist(),
            "time_s": run.perforation_time.tolist(),
            "target_index": run.perforation_index.tolist()}


def _region_json(region) -> dict:
    d = {"type": type(region).__name__}
    for f in dataclasses.fields(region):
        d[f.name + "_mm" if f.name != "normal_out" else f.name] = (
            np.asarray(getattr(region, f.name)) * (1e3 if f.name != "normal_out" else 1.0)
        ).tolist()
    return d


def _replays(folder: Path, runs: dict) -> dict:
    """Meshcat pages: the guidance run animated, the transparent run as a ghost."""
    from falcon_twin.replay import write_html  # deferred: meshcat

    pages = {}
    for name, by_mode in runs.items():
        main_mode = "guidance" if "guidance" in by_mode else next(iter(by_mode))
        logs = [RunLog.load(folder / f"{name}_{main_mode}.csv")]
        if "transparent" in by_mode and main_mode != "transparent":
            logs.append(RunLog.load(folder / f"{name}_transparent.csv"))
        path = write_html(logs, folder / f"replay_{name}.html")
        pages[name] = path.name
    return pages


def checks(report: dict) -> dict:
    """The issue's acceptance checks on the metrics: guidance mean error below 1 mm; the
    transparent mean error vector within 30 % of ``|bias|`` of the operator's bias."""
    bias = np.asarray(report["operator"]["bias"]) * 1e3
    out = {}
    for name, entry in report["robots"].items():
        modes = entry["modes"]
        c = {}
        if "guidance" in modes:
            c["guidance_mean_below_1mm"] = bool(modes["guidance"]["error_mean_mm"] < 1.0)
        if "transparent" in modes:
            vec = np.asarray(modes["transparent"]["mean_error_vector_mm"])
            c["transparent_bias_mm"] = float(np.linalg.norm(vec - bias))
            c["transparent_shows_bias"] = bool(np.linalg.norm(vec - bias)
                                               < 0.3 * np.linalg.norm(bias))
        if "forbidden" in modes:
            c["forbidden_regions_never_entered"] = not modes["forbidden"]["region_entered"]
        out[name] = c
    return out


def format_report(report: dict) -> str:
    lines = [f"guidance experiment (reference: freehand {REFERENCE['freehand_mm']} mm, robot "
             f"guidance {REFERENCE['robot_guidance_mm']} mm mean targeting error)",
             f"{'robot':<10} {'mode':<12} {'mean mm':>8} {'max mm':>8} {'s/target':>9} "
             f"{'F_op N':>7} {'F_fix N':>8} {'W+ J':>7} {'W- J':>7} {'clear mm':>9}"]
    for name, entry in report["robots"].items():
        for mode, m in entry["modes"].items():
            clear = m["region_clearance_mm"]
            if m["status"] == "failed" and m["error_mean_mm"] is None:
                lines.append(f"{name:<10} {mode:<12} FAILED at t = {m['time_s']:.2f} s: "
                             f"{m['reason']}")
                continue
            lines.append(
                f"{name:<10} {mode:<12} {m['error_mean_mm']:8.3f} {m['error_max_mm']:8.3f} "
                f"{m['time_per_target_mean_s']:9.2f} {m['peak_operator_force_N']:7.2f} "
                f"{m['peak_fixture_force_N']:8.2f} {m['fixture_work_positive_J']:7.3f} "
                f"{m['fixture_work_negative_J']:7.3f} "
                f"{'' if clear is None else format(clear, '9.2f')}"
                + ("" if m["completed"] else "  (plan not completed)")
            )
            if m["status"] == "failed":
                lines.append(f"{'':<10} {mode:<12} FAILED at t = {m['time_s']:.2f} s: "
                             f"{m['reason']}")
    for name, c in report.get("checks", {}).items():
        lines.append(f"checks {name}: " + ", ".join(f"{k}={v}" for k, v in c.items()))
    if report.get("status") == "failed":
        lines.append(f"FAILED: {len(report['failures'])} run(s)")
    if "folder" in report:
        lines.append(f"results in {report['folder']}")
    return "\n".join(lines)


def hardware_report(run: PlanRun, backend: str) -> str:
    """What a guidance run on serial/hil measured: targeting error per perforation and region
    clearance (on the plant's truth on the co-simulation, on the estimate on hardware), and
    OK or FAILED with the reason and time."""
    m = run.metrics()
    src = "true position" if run.truth else "encoder estimate"
    lines = [f"{run.params.name} {run.mode} on {backend} (encoders: {m['encoder_mode']}): "
             f"{m['perforations']} of {m['targets']} targets perforated"]
    if m["perforations"]:
        per = ", ".join(f"{e:.2f}" for e in m["error_per_target_mm"])
        lines.append(f"  targeting error ({src}): mean {m['error_mean_mm']:.2f} mm, max "
                     f"{m['error_max_mm']:.2f} mm; per target [{per}] mm")
    if "estimate_error_at_perforation_max_mm" in m:
        lines.append(f"  estimate vs truth at the perforations: up to "
                     f"{m['estimate_error_at_perforation_max_mm']:.2f} mm")
    if m["region_clearance_mm"] is not None:
        lines.append(f"  forbidden regions: clearance {m['region_clearance_mm']:.2f} mm ({src})"
                     + (" ENTERED" if m["region_entered"] else ""))
    if m["status"] == "failed":
        when = "" if m.get("time_s") is None else f" at t = {m['time_s']:.2f} s"
        lines.append(f"  FAILED{when}: {m['reason']}")
    else:
        lines.append("  OK")
    return "\n".join(lines)


def run_hardware(robot: str | Path | FalconParams, mode: str, backend: str, *,
                 plan_file: str | Path | None = None, n_targets: int | None = None,
                 center: str = "home", cloud_z: float = 0.1, port: str | None = None,
                 pedal=None, fixtures: FixtureConfig | None = None,
                 operator: OperatorConfig | None = None, seed: int = 0,
                 encoder: str = "auto", out: str | Path | None = None,
                 run_logs: bool = True, live=None, progress=None) -> tuple[PlanRun, dict]:
    """The guidance experiment on ``backend`` (``"serial"`` or ``"hil"``, :func:`run_on_backend`)
    for one robot (a preset, a parameter file or a FalconParams) and one mode; writes
    ``metrics_<backend>.json`` and (``run_logs``) the run log ``<robot>_<mode>_<backend>.csv.gz``
    to the results folder (``out``, default ``results/guidance``). ``pedal(state) -> bool``
    marks each perforation (None: the simulated operator on ``"hil"``, Enter on stdin on
    ``"serial"``, announced on ``progress``). ``live``: an open
    :class:`falcon_twin.replay.live.LiveView`. Returns the run and its metrics (the metrics
    carry ``folder``)."""
    params = robot if isinstance(robot, FalconParams) else FalconParams.resolve(str(robot))
    plan, regions = _plan_for(params, plan_file, n_targets, center, cloud_z)
    if pedal is None and backend != "hil" and progress is not None:
        print(f"{len(plan)} targets; press Enter at each perforation", file=progress)
    folder = results_dir(out, "guidance")
    log = folder / f"{params.name}_{mode}_{backend}.csv.gz" if run_logs else None
    if live is not None:
        live.begin(params, f"{params.name} / {mode} ({backend})", targets=plan.positions)
    run = run_on_backend(params, plan, mode, backend, port=port, pedal=pedal,
                         fixtures=fixtures, regions=regions, log_path=log, operator=operator,
                         seed=seed, encoder=encoder,
                         on_period=None if live is None else live.update)
    metrics = run.metrics()
    write_json(folder / f"metrics_{backend}.json", metrics)
    return run, {**metrics, "folder": str(folder)}

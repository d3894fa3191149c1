"""Issue 12's acceptance figures on the co-simulation (the real firmware ELF under simavr
driving the MuJoCo plant with gravity), quadrature build, original robot:

1. guidance with the simulated operator pushing the plant (its hand is the plant's external
   force): mean targeting error on the first four targets of the 12-core plan (goal < 1 mm);
2. the Fig 19 ellipse under P, PD and PID: e-stops, PID RMSE against the same case on the
   simulator (goal within 2x), the estimate's largest distance to the plant's truth (goal
   0.5 mm);
3. compare of the simulator's and the co-simulation's PID ellipse logs: the pipeline delay it
   reports from the logs against the one measured from the co-simulation's own records (goal
   within 2 ms), also with 8 ms more on the link; and the positions' lag, apart.

The same guidance plan and the P and PID ellipses also run on the simulator, beside them.
:func:`run_acceptance` runs them and writes every figure to ``acceptance.json`` beside the run
logs (``scripts/docs_figures.py`` writes docs/twin.md's two tables from it);
``.venv/bin/python experiments/hil_acceptance.py [--periods P]`` prints them and exits 1 when
a goal is missed (each figure is printed either way).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from falcon_twin import FalconParams
from falcon_twin.control.gains import HAND_TUNED
from falcon_twin.experiments import ellipse
from falcon_twin.experiments.guidance import _plan_for, hardware_report, run_on_backend, run_one
from falcon_twin.experiments.results import results_dir
from falcon_twin.jsonio import write_json
from falcon_twin.logs import RunLog
from falcon_twin.twin.compare import compare
from falcon_twin.twin.delay import pipeline_reference

__all__ = ["run_acceptance"]


def run_acceptance(periods: float = 1.0, out: str | Path | None = None, *,
                   stream=None) -> dict:
    """Issue 12's acceptance runs on the co-simulation (module docstring), the run logs and
    ``acceptance.json`` in ``out`` (default ``results/hil_acceptance``); each figure with PASS
    or FAIL is printed to ``stream`` (None: silent). Returns (and writes) ``{"passed", "out",
    "periods", "guidance", "sim_guidance", "ellipse", "sim_ellipse", "pid_ratio",
    "pipeline"}``: whether every goal was met, the folder, the ellipse turns, the guidance
    runs' metrics (co-simulation, simulator), the ellipse cases
    (:func:`falcon_twin.experiments.ellipse.run_case` figures; the simulator's P and PID), the
    PID RMSE ratio co-simulation / simulator and, per link delay in ms, the pipeline delay
    compare reports, the co-simulation records' one (mean and spread), its error and the
    positions' lag (s)."""
    out = results_dir(out, "hil_acceptance")
    p = FalconParams.preset("original")
    ok = True
    figures: dict = {"out": str(out), "periods": periods, "pid_ratio": None, "pipeline": {}}

    def say(line: str) -> None:
        if stream is not None:
            print(line, file=stream, flush=True)

    plan, regions = _plan_for(p, None, 4)
    run = run_on_backend(p, plan, "guidance", "hil", encoder="quadrature", regions=regions)
    m = run.metrics()
    figures["guidance"] = m
    figures["sim_guidance"] = run_one(p, plan, "guidance", encoder="quadrature",
                                      regions=regions).metrics()
    say(hardware_report(run, "hil"))
    goal = m["status"] == "ok" and m["error_mean_mm"] < 1.0
    say(f"guidance, first 4 targets: mean error {m['error_mean_mm']:.2f} mm (goal < 1 mm) "
          f"{'PASS' if goal else 'FAIL'}")
    ok &= goal

    g = HAND_TUNED
    cases = [ellipse.Case("original P", "original", g["kp"]),
             ellipse.Case("original PD", "original", g["kp"], kd=g["kd"]),
             ellipse.Case("original PID", "original", g["kp"], kd=g["kd"], ki=g["ki"])]
    hil = {}
    cosims = {}

    def recorder(key):
        def hook(robot):
            robot.cosim.record = True
            cosims[key] = robot.cosim
        return hook

    for case in cases:
        _, hil[case.label] = ellipse.run_case(
            case, p, backend="hil", periods=periods, control_period=2e-3,
            log_path=out / f"hil_{case.label.split()[-1]}.csv",
            on_backend=recorder(0.0) if case is cases[2] else None)
    _, late = ellipse.run_case(cases[2], p, backend="hil", periods=periods,
                               control_period=2e-3, log_path=out / "hil_PID_link8ms.csv",
                               on_backend=recorder(0.008), link_delay=0.008)
    _, sim = ellipse.run_case(cases[2], p, periods=periods, log_path=out / "sim_PID.csv")
    _, sim_p = ellipse.run_case(cases[0], p, periods=periods)
    figures["ellipse"] = hil
    figures["sim_ellipse"] = {cases[0].label: sim_p, cases[2].label: sim}
    say("ellipse on the co-simulation (quadrature build), original robot:")
    for label, r in hil.items():
        if r["status"] == "failed":
            say(f"  {label}: FAILED at t = {r['time_s']:.3f} s: {r['reason']}")
            ok = False
            continue
        rmse = float(np.hypot(r["rmse_mm"]["x"], r["rmse_mm"]["y"]))
        est = r["max_estimate_error_mm"]
        say(f"  {label}: RMSE xy {rmse:.2f} mm, z {r['rmse_mm']['z']:.2f} mm; estimate within "
              f"{est:.2f} mm of the truth (goal 0.5 mm) {'PASS' if est <= 0.5 else 'FAIL'}")
        ok &= est <= 0.5
    pid = hil["original PID"]
    if pid["status"] == "ok" and sim["status"] == "ok":
        ratio = (np.linalg.norm(list(pid["rmse_mm"].values()))
                 / np.linalg.norm(list(sim["rmse_mm"].values())))
        say(f"  PID RMSE co-simulation / simulator: {ratio:.1f} (goal <= 2) "
              f"{'PASS' if ratio <= 2 else 'FAIL'}")
        figures["pid_ratio"] = float(ratio)
        ok &= ratio <= 2
    for link, name, run in ((0.0, "hil_PID.csv", pid), (0.008, "hil_PID_link8ms.csv", late)):
        if run["status"] != "ok" or sim["status"] != "ok":
            say(f"compare, link delay {link * 1e3:.0f} ms: FAILED: a run failed "
                  f"({run.get('reason') or sim.get('reason')})")
            ok = False
            continue
        ref = pipeline_reference(cosims[link])
        c = compare(RunLog.load(out / "sim_PID.csv"), RunLog.load(out / name))
        err = abs(c.pipeline_delay - ref.total[0])
        say(f"compare sim vs co-simulation PID, link delay {link * 1e3:.0f} ms: pipeline "
              f"delay {c.pipeline_delay * 1e3:.2f} ms (confidence {c.pipeline_confidence:.0%}; "
              f"{c.pipeline_method}); from the co-simulation's records {ref.total[0] * 1e3:.2f} "
              f"+- {ref.total[1] * 1e3:.2f} ms (sensing {ref.sensing[0] * 1e3:.2f}, actuation "
              f"{ref.actuation[0] * 1e3:.2f} ms, {ref.commands} setpoints); error "
              f"{err * 1e3:.2f} ms (goal 2 ms) {'PASS' if err <= 2e-3 else 'FAIL'}; positions' "
              f"lag {c.delay * 1e3:.2f} ms (confidence {c.confidence:.0%})")
        figures["pipeline"][f"{link * 1e3:g}"] = {
            "compare_s": c.pipeline_delay, "records_s": ref.total[0],
            "records_spread_s": ref.total[1], "error_s": err, "positions_lag_s": c.delay}
        ok &= err <= 2e-3
    figures = {"passed": bool(ok), **figures}
    write_json(out / "acceptance.json", figures)
    say(f"run logs and acceptance.json in {out}/")
    return figures


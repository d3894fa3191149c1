"""Issue 12's acceptance figures on the co-simulation (the real firmware ELF under simavr
driving the MuJoCo plant with gravity), quadrature build, original robot:

1. guidance with the simulated operator pushing the plant (its hand is the plant's external
   force): mean targeting error on the first four targets of the 12-core plan (goal < 1 mm);
2. the Fig 19 ellipse under P, PD and PID: e-stops, PID RMSE against the same case on the
   simulator (goal within 2x), the estimate's largest distance to the plant's truth (goal
   0.5 mm);
3. compare of the simulator's and the co-simulation's PID ellipse logs: the delay it reports.

Run from the repository root: ``.venv/bin/python experiments/hil_acceptance.py [--periods P]``;
exits 1 when a goal is missed (each figure is printed either way).
"""

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from falcon_twin import FalconParams
from falcon_twin.experiments import ellipse
from falcon_twin.guidance.experiment import _plan_for, hardware_report, run_on_backend
from falcon_twin.logs import RunLog
from falcon_twin.twin.compare import compare


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=float, default=1.0, help="ellipse turns (default 1)")
    parser.add_argument("--out", type=Path, default=None, help="folder for the run logs")
    args = parser.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="hil_acceptance_"))
    out.mkdir(parents=True, exist_ok=True)
    p = FalconParams.preset("original")
    ok = True

    plan, regions = _plan_for(p, None, 4)
    run = run_on_backend(p, plan, "guidance", "hil", encoder="quadrature", regions=regions)
    m = run.metrics()
    print(hardware_report(run, "hil"))
    goal = m["status"] == "ok" and m["error_mean_mm"] < 1.0
    print(f"guidance, first 4 targets: mean error {m['error_mean_mm']:.2f} mm (goal < 1 mm) "
          f"{'PASS' if goal else 'FAIL'}")
    ok &= goal

    g = ellipse.GAINS
    cases = [ellipse.Case("original P", "original", g["kp"]),
             ellipse.Case("original PD", "original", g["kp"], kd=g["kd"]),
             ellipse.Case("original PID", "original", g["kp"], kd=g["kd"], ki=g["ki"])]
    hil = {}
    for case in cases:
        _, hil[case.label] = ellipse.run_case(
            case, p, backend="hil", periods=args.periods, control_period=2e-3,
            log_path=out / f"hil_{case.label.split()[-1]}.csv")
    _, sim = ellipse.run_case(cases[2], p, periods=args.periods, log_path=out / "sim_PID.csv")
    print("ellipse on the co-simulation (quadrature build), original robot:")
    for label, r in hil.items():
        if r["status"] == "failed":
            print(f"  {label}: FAILED at t = {r['time_s']:.3f} s: {r['reason']}")
            ok = False
            continue
        rmse = float(np.hypot(r["rmse_mm"]["x"], r["rmse_mm"]["y"]))
        est = r["max_estimate_error_mm"]
        print(f"  {label}: RMSE xy {rmse:.2f} mm, z {r['rmse_mm']['z']:.2f} mm; estimate within "
              f"{est:.2f} mm of the truth (goal 0.5 mm) {'PASS' if est <= 0.5 else 'FAIL'}")
        ok &= est <= 0.5
    pid = hil["original PID"]
    if pid["status"] == "ok" and sim["status"] == "ok":
        ratio = (np.linalg.norm(list(pid["rmse_mm"].values()))
                 / np.linalg.norm(list(sim["rmse_mm"].values())))
        print(f"  PID RMSE co-simulation / simulator: {ratio:.1f} (goal <= 2) "
              f"{'PASS' if ratio <= 2 else 'FAIL'}")
        ok &= ratio <= 2
        c = compare(RunLog.load(out / "sim_PID.csv"), RunLog.load(out / "hil_PID.csv"))
        print(f"compare sim vs co-simulation PID: delay {c.delay * 1e3:.2f} ms (confidence "
              f"{c.confidence:.0%}); the reference from the co-simulation's own timestamps is "
              "not measured yet")
        for w in c.warnings:
            print(f"  warning: {w}")
    print(f"run logs in {out}/")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

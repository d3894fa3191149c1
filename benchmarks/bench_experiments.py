"""Benchmark: wall time of the two long experiments, as the CLI runs them.

* ``demo``: ``falcon-twin demo`` (the Fig 19 ellipse, six cases, one turn each, run logs and
  plots; goal under 15 s of wall time);
* ``guidance``: ``falcon-twin guidance`` (12 targets x 4 modes x 2 robots, run logs and plots;
  goal under 45 s).

Each is run through its library function into a temporary folder, with the runs spread over
the cores as the CLI does (``--workers 1``: in turn). Printed per experiment: wall time against
the goal, CPU time (this process and its workers), simulated seconds and their ratio to the wall
time, and the load average before and after: on the shared 2-core machine the wall clock also
measures the other jobs, the CPU time does not. No test asserts these figures.
``--periods P`` (ellipse turns of the demo) and ``--targets N`` (the first N targets of the
guidance plan) shorten the runs; the goals are those of the full runs (the defaults).

    .venv/bin/python benchmarks/bench_experiments.py [demo] [guidance] [--workers N]
"""

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

from benchrun import BenchRun, add_json_argument, goal


def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _demo(folder: Path, workers, args):
    from falcon_twin.experiments import ellipse

    m = ellipse.run_experiment(folder, workers=workers, periods=args.periods)
    sim = sum(r.get("steps", 0) for r in m["cases"]) * m["control_period_s"]
    return m["status"], sim


def _guidance(folder: Path, workers, args):
    from falcon_twin.experiments.guidance import run_experiment

    m = run_experiment(out=folder, workers=workers, n_targets=args.targets)
    sim = sum(r["duration_s"] for e in m["robots"].values() for r in e["modes"].values())
    return m["status"], sim


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("which", nargs="*", help="demo, guidance (default both)")
    ap.add_argument("--workers", type=int, default=None,
                    help="processes (default one per core; 1: the runs in turn)")
    ap.add_argument("--periods", type=float, default=1.0,
                    help="demo: ellipse turns per case (default 1, the demo's)")
    ap.add_argument("--targets", type=int, default=None, metavar="N",
                    help="guidance: the first N targets of the plan (default all 12)")
    add_json_argument(ap, "experiments")
    args = ap.parse_args(argv)
    bench = BenchRun(__file__, argv)
    if not args.periods > 0:
        ap.error(f"--periods must be positive, got {args.periods}")
    if args.targets is not None and args.targets < 1:
        ap.error(f"--targets must be at least 1, got {args.targets}")
    goals = {"demo": 15.0, "guidance": 45.0}
    runners = {"demo": _demo, "guidance": _guidance}
    failed = False
    rows, goal_rows = {}, []
    for name in args.which or ["demo", "guidance"]:
        if name not in runners:
            ap.error(f"unknown experiment {name!r}; choose from demo, guidance")
        load0 = os.getloadavg()[0]
        with tempfile.TemporaryDirectory() as tmp:
            w0, c0 = time.perf_counter(), _cpu()
            status, sim = runners[name](Path(tmp), args.workers, args)
            wall, cpu = time.perf_counter() - w0, _cpu() - c0
        load1 = os.getloadavg()[0]
        verdict = "within" if wall < goals[name] else "OVER"
        failed |= status != "ok"
        print(f"{name:<9} wall {wall:6.1f} s ({verdict} the {goals[name]:g} s goal)   CPU "
              f"{cpu:6.1f} s   simulated {sim:6.1f} s = {sim / wall:5.1f}x the wall time   "
              f"load {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores   status {status}")
        rows[name] = {"wall_s": wall, "cpu_s": cpu, "simulated_s": sim,
                      "simulated_over_wall": sim / wall, "load_average_1min_start": load0,
                      "load_average_1min_end": load1, "status": status}
        full = args.periods == 1.0 if name == "demo" else args.targets is None
        if full:  # the goals are the full runs'
            goal_rows.append(goal(f"{name}, wall time", wall, "<=", goals[name], "s",
                                  met=wall < goals[name]))
        rows[name]["full_run"] = full
    bench.write(args.json, {"workers": args.workers, "periods": args.periods,
                            "targets": args.targets, "experiments": rows}, goal_rows)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

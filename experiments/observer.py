"""The direction observer for single-channel encoders, measured (issue 12, section 2).

    .venv/bin/python experiments/observer.py                 # co-simulation (real firmware)
    .venv/bin/python experiments/observer.py --backend sim   # MuJoCo only, faster

On the co-simulation (the firmware ELF in simavr driving the MuJoCo plant with gravity, the
original robot) it runs:

- ``hold``: the platform held for ``--hold`` s (board time) at the pose of the homing sensors,
  from the end of the board's homing on, under the haptic PID of the ellipse experiment;
- ``ellipse``: the Fig 19 ellipse (thesis 6.2) after its 2 s lead-in, same controller;
- ``guidance``: the guidance plan's first ``--targets`` targets (12-core plan, guidance mode)
  with the simulated operator pushing the plant (its hand is the plant's external force);

each with the single-channel build and the board's direction latch alone (the estimate is the
board's count), the same build with :class:`~falcon_twin.control.DirectionObserver` at the
board's latch rest of 30 ms (default), 1 ms and 0 (``rest_time=0``: the board applies a
reversed command after one tick at zero instead of holding it until the motor rests; the
observer decides each edge's direction), and the quadrature build. It prints, per run, the
estimate error against the plant's truth (platform mm, joint rad) and the tracking or
targeting error; a run that e-stopped or failed prints FAILED with the reason, and the script
exits non-zero then (the table of docs/control.md shows such runs: it exits 1). Every run's
figures go to ``--out``/observer.json (default results/observer), from which
``scripts/docs_figures.py`` writes that table. The runs: :mod:`falcon_twin.experiments.observer`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from falcon_twin.cli.common import robot as robot_argument
from falcon_twin.control.gains import HAND_TUNED as GAINS
from falcon_twin.experiments.observer import (
    CONTROL_PERIOD,
    SETTLE,
    TASKS,
    VARIANTS,
    format_row,
    run_variant,
)
from falcon_twin.experiments.results import results_dir
from falcon_twin.jsonio import write_json


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", choices=("hil", "sim"), default="hil")
    ap.add_argument("--robot", type=robot_argument, default="original", metavar="PRESET_OR_FILE",
                    help="robot: a preset or a parameter file (default original)")
    ap.add_argument("--hold", type=float, default=10.0, help="hold duration, s (board time)")
    ap.add_argument("--periods", type=float, default=1.0, help="ellipse periods")
    ap.add_argument("--targets", type=int, default=3, help="guidance: first targets of the plan")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma list of " + ", ".join(TASKS))
    ap.add_argument("--variants", default=None,
                    help=f"comma list of variant numbers 1..{len(VARIANTS)} (default all)")
    ap.add_argument("--gravity-compensation", action="store_true",
                    help="hold and ellipse: add the model's gravity torques (eq 42)")
    ap.add_argument("--out", type=Path, default=None,
                    help="folder of observer.json, every run's figures (default "
                         "results/observer)")
    args = ap.parse_args(argv)
    params = args.robot
    tasks = [t for t in args.tasks.split(",") if t]
    for t in tasks:
        if t not in TASKS:
            ap.error(f"unknown task {t!r}; tasks: {', '.join(TASKS)}")
    variants = VARIANTS
    if args.variants:
        try:
            variants = [VARIANTS[int(k) - 1] for k in args.variants.split(",")]
        except (ValueError, IndexError):
            ap.error(f"--variants takes numbers 1..{len(VARIANTS)}, got {args.variants!r}")
    print(f"direction observer, {params.name} robot, backend {args.backend}, haptic PID "
          f"(kp {GAINS['kp']:g} N/m, kd {GAINS['kd']:g} N s/m, ki {GAINS['ki']:g} N/(m s)), "
          f"control period {CONTROL_PERIOD * 1e3:g} ms"
          + (", gravity compensation" if args.gravity_compensation else ""))
    print("  estimate: |x_est - x_true| max and RMS (mm), joint max |theta_est - theta_true| "
          "(rad);")
    print("  hold: tracking max from the end of homing, after " + " s and after ".join(
        f"{s:g}" for s in SETTLE) + " s (mm); ellipse: tracking RMSE and max after the lead-in "
          "(mm);")
    print(f"  guidance (first {args.targets} targets, guidance mode, simulated operator): "
          "targeting error mean and max (mm), perforations")
    print(f"  {'task':<8} {'run':<28} {'est max':>8} {'rms':>7} {'joint':>8} "
          f"{'track':>8} {'':>8} {'':>8} {'t (s)':>7}")
    failed = False
    results: dict = {}
    for task in tasks:
        for label, encoder, observer, rest in variants:
            r = run_variant(task, params, args.backend, encoder, observer, rest,
                            hold=args.hold, periods=args.periods, targets=args.targets,
                            gravity_compensation=args.gravity_compensation)
            results[(task, label)] = r
            failed |= "failed" in r
            print(format_row(task, label, r), flush=True)
    folder = results_dir(args.out, "observer")
    write_json(folder / "observer.json", {
        "robot": params.name, "backend": args.backend, "control_period_s": CONTROL_PERIOD,
        "hold_s": args.hold, "periods": args.periods, "targets": args.targets,
        "gravity_compensation": args.gravity_compensation,
        "runs": [{"task": task, "label": label, **r} for (task, label), r in results.items()]})
    print(f"figures in {folder}/observer.json")
    if failed:
        print("FAILED: " + "; ".join(f"{task} {label}" for (task, label), r in results.items()
                                     if "failed" in r))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

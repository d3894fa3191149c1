"""CLI of the environments area: ``tune``.

``falcon-twin tune`` tunes the gains of the Fig 18 force controller through
``FalconTwin/GainTuning-v0`` (:mod:`falcon_twin.experiments.tune`), writes one gains file per robot
(``gains_<robot>.toml``, loaded by :func:`falcon_twin.envs.gains.load_gains`) and a
``metrics.json``, and prints the held-out RMSE of the hand-tuned and the tuned gains and the
tuning's evaluations per second. The evaluations' segments run on a process pool of
``--workers`` processes (default one per core), or on a Dask cluster with ``--scheduler``; the
robots are tuned side by side on it. Results are those of ``--workers 1`` (the reference run
in this process).
"""

from __future__ import annotations

import argparse
import math

from falcon_twin.cli.common import (
    add_out_argument,
    add_quiet_argument,
    add_robot_argument,
    add_scheduler_argument,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    robots,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune", help="tune the PID force-control gains through GainTuning-v0 (scipy)",
        description="Bounded Nelder-Mead over the log-scaled gains (kp, ki, kd) from the "
                    "hand-tuned defaults, on random smooth paths and point-to-point moves "
                    "between biopsy targets; checked on held-out ones, and on the Fig 19 "
                    "ellipse.")
    add_robot_argument(p, None, repeatable=True, shown="original and optimized",
                       role="robot to tune")
    add_out_argument(p, "results/tune")
    p.add_argument("--maxfev", type=positive_int, default=40,
                   help="evaluations per robot (default 40)")
    p.add_argument("--segments", type=positive_int, default=3,
                   help="training segments per evaluation (default 3)")
    p.add_argument("--segment-duration", type=positive_float, default=2.0,
                   help="s per training segment (default 2)")
    p.add_argument("--heldout-duration", type=positive_float, default=4.0,
                   help="s of each held-out reference (default 4)")
    p.add_argument("--ellipse-duration", type=nonnegative_float, default=2 * math.pi / 0.5,
                   help="s of the Fig 19 ellipse reported after its lead-in (default one "
                        "turn, 12.6 s; 0 skips it)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the training segments")
    p.add_argument("--workers", type=positive_int, default=None, metavar="N",
                   help="processes that run the evaluations' segments (default: one per core; "
                        "1 runs them in this process); ignored with --scheduler")
    add_scheduler_argument(p, "the segments")
    add_quiet_argument(p)
    p.set_defaults(func=_tune)


def _tune(args) -> int:
    from falcon_twin.experiments.tune import format_report, run_experiment

    metrics = run_experiment(robots(args.robot), args.out, maxfev=args.maxfev,
                             segments=args.segments,
                             segment_duration=args.segment_duration,
                             heldout_duration=args.heldout_duration,
                             ellipse_duration=args.ellipse_duration or None, seed=args.seed,
                             workers=args.workers, scheduler=args.scheduler,
                             progress=not args.quiet)
    print(format_report(metrics))
    return 1 if metrics["status"] == "failed" else 0

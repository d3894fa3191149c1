"""CLI of the environments area: ``tune``.

``falcon-twin tune`` tunes the gains of the Fig 18 force controller through
``FalconTwin/GainTuning-v0`` (:mod:`falcon_twin.experiments.tune`), writes one gains file per robot
(``gains_<robot>.toml``, loaded by :func:`falcon_twin.envs.gains.load_gains`) and a
``metrics.json``, and prints the held-out RMSE of the hand-tuned and the tuned gains and the
tuning's evaluations per second. The evaluations' segments run on a process pool of
``--workers`` processes (default one per core), or on a Dask cluster with ``--address``; the
robots are tuned side by side on it. Results are those of ``--workers 1`` (the reference run
in this process).
"""

from __future__ import annotations

import argparse
import math

from falcon_twin.params import PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "tune", help="tune the PID force-control gains through GainTuning-v0 (scipy)",
        description="Bounded Nelder-Mead over the log-scaled gains (kp, ki, kd) from the "
                    "hand-tuned defaults, on random smooth paths and point-to-point moves "
                    "between biopsy targets; checked on held-out ones, and on the Fig 19 "
                    "ellipse.")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--preset", nargs="+", default=None, choices=sorted(PRESETS),
                       help="robots to tune (default: original optimized)")
    group.add_argument("--params", default=None, metavar="FILE",
                       help="robot parameter file (TOML, mm and degrees)")
    p.add_argument("--out", default=None, help="results folder (default results/tune)")
    p.add_argument("--maxfev", type=int, default=40,
                   help="evaluations per robot (default 40)")
    p.add_argument("--segments", type=int, default=3,
                   help="training segments per evaluation (default 3)")
    p.add_argument("--segment-duration", type=float, default=2.0,
                   help="s per training segment (default 2)")
    p.add_argument("--heldout-duration", type=float, default=4.0,
                   help="s of each held-out reference (default 4)")
    p.add_argument("--ellipse-duration", type=float, default=2 * math.pi / 0.5,
                   help="s of the Fig 19 ellipse reported after its lead-in (default one "
                        "turn, 12.6 s; 0 skips it)")
    p.add_argument("--seed", type=int, default=0, help="seed of the training segments")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="processes that run the evaluations' segments (default: one per core; "
                        "1 runs them in this process); ignored with --address")
    p.add_argument("--address", default=None, metavar="tcp://HOST:PORT",
                   help="Dask scheduler: run the segments on that cluster instead (workers "
                        "need falcon_twin installed; pip install 'falcon_twin[distributed]')")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_tune)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {text!r}")
    return value


def _tune(args) -> int:
    from falcon_twin.experiments.tune import format_report, run_experiment

    robots = [args.params] if args.params else (args.preset or ["original", "optimized"])
    metrics = run_experiment(robots, args.out, maxfev=args.maxfev, segments=args.segments,
                             segment_duration=args.segment_duration,
                             heldout_duration=args.heldout_duration,
                             ellipse_duration=args.ellipse_duration or None, seed=args.seed,
                             workers=args.workers, address=args.address,
                             progress=not args.no_progress)
    print(format_report(metrics))
    return 1 if metrics["status"] == "failed" else 0

"""CLI of the environments area: ``tune``.

``falcon-twin tune`` tunes the gains of the Fig 18 force controller through
``FalconTwin/GainTuning-v0`` (:mod:`falcon_twin.envs.tuning`), writes one gains file per robot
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
import time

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
                       help="robot to tune")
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
    from concurrent.futures import ThreadPoolExecutor

    from falcon_twin.envs.tuning import default_workers, process_pool, tune_robot
    from falcon_twin.experiments.results import results_dir, write_index, write_json

    tuned = robots(args.robot)
    folder = results_dir(args.out, "tune")
    workers = default_workers() if args.workers is None else args.workers
    client = executor = None
    if args.scheduler:
        from falcon_twin.optimize.distributed import connect

        client = connect(args.scheduler)
        executor = client.get_executor(pure=False)
        where = f"the Dask cluster at {args.scheduler}"
    elif workers > 1:
        executor = process_pool(workers)
        where = f"{workers} worker processes"
    else:
        where = "this process"

    def one(i_robot):
        i, robot = i_robot
        return tune_robot(robot, folder, heldout_duration=args.heldout_duration,
                          ellipse_duration=args.ellipse_duration or None,
                          maxfev=args.maxfev, segments=args.segments,
                          segment_duration=args.segment_duration, seed=args.seed,
                          progress=not args.quiet, progress_position=i,
                          executor=executor)

    t0 = time.perf_counter()
    try:
        if executor is None:
            results = [one(ir) for ir in enumerate(tuned)]
        else:  # the robots side by side: their segments fill the workers together
            with ThreadPoolExecutor(len(tuned)) as threads:
                results = list(threads.map(one, enumerate(tuned)))
    finally:
        if client is not None:
            client.close()
        elif executor is not None:
            executor.shutdown(cancel_futures=True)
    wall = time.perf_counter() - t0
    for r in results:
        print(_report(r))
    evaluations = sum(r["evaluations"] for r in results)
    print(f"tuning: {evaluations} evaluations in {wall:.1f} s with the held-out checks "
          f"({where}); tuning alone "
          + ", ".join(f"{r['robot']} {r['evaluations_per_second']:.3f}" for r in results)
          + " evaluations/s")
    unstable = [r["robot"] for r in results if r["heldout_tuned"]["unstable"]]
    metrics = {"robots": results, "status": "failed" if unstable else "ok",
               "workers": None if args.scheduler else workers, "address": args.scheduler,
               "wall_seconds": wall}
    write_json(folder / "metrics.json", metrics)
    write_index(folder, title="tune: PID gains tuned on the gym env, checked on held-out "
                              "references", metrics=metrics, tables={"robots": results})
    print(f"gains files and metrics.json in {folder}/")
    if unstable:  # a tuned controller that e-stops or runs off on a held-out reference
        print(f"FAILED: the tuned gains of {', '.join(unstable)} are unstable on a held-out "
              "reference")
        return 1
    return 0


def _report(r: dict) -> str:
    g, d = r["gains"], r["default_gains"]
    before, after = r["heldout_default"], r["heldout_tuned"]
    return "\n".join([
        f"{r['robot']}: {r['evaluations']} evaluations in {r['tune_seconds']:.1f} s "
        f"({r['evaluations_per_second']:.3f} evaluations/s; {r['optimiser_status']})",
        f"  hand-tuned kp {d['kp']:.1f} N/m, ki {d['ki']:.1f} N/(m s), kd {d['kd']:.2f} N s/m",
        f"  tuned      kp {g['kp']:.1f} N/m, ki {g['ki']:.1f} N/(m s), kd {g['kd']:.2f} N s/m",
        f"  training cost {r['default_training_cost_mm']:.3f} -> {r['training_cost_mm']:.3f} mm",
        f"  held-out RMSE (biopsy point-to-point, random path) {before['rmse_norm_mm']:.3f} "
        f"-> {after['rmse_norm_mm']:.3f} mm ({r['heldout_rmse_cut_percent']:.0f} % less)"
        + ("  UNSTABLE" if after["unstable"] else ""),
        *([f"  Fig 19 ellipse RMSE {r['ellipse_default']['rmse_norm_mm']:.3f} -> "
           f"{r['ellipse_tuned']['rmse_norm_mm']:.3f} mm"] if "ellipse_tuned" in r else []),
        f"  gains file {r['gains_file']}",
    ])

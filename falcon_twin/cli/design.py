"""CLI of the designer: ``falcon-twin design`` (a Pareto front of force, coverage and size).

Millimetres and degrees in the files a person types (the bounds file) and reads; SI inside.
"""

from __future__ import annotations

import argparse
import sys

from falcon_twin.cli.common import (
    add_cloud_argument,
    add_out_argument,
    add_quiet_argument,
    add_robot_argument,
    add_scheduler_argument,
    cloud_from_args,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "design", help="multi-objective designer: NSGA-II front of coverage, force in every "
                       "direction and size on a pose cloud; saves a knee-point pick")
    p.add_argument("--bounds", default=None, metavar="FILE",
                   help="design space (TOML, [bounds] name = [low, high] in mm / deg); "
                        "default: a 40-150, b 60-300, d 10-40, r 20-150, pv0 10-100, "
                        "z 50-400 mm, knee_max 110-175 deg")
    add_cloud_argument(p)
    add_robot_argument(p, role="base robot: drive, c, s, phi, crank stops")
    p.add_argument("--designs", type=positive_int, default=20000,
                   help="designs evaluated (20000)")
    p.add_argument("--pop", type=positive_int, default=200, help="NSGA-II population (200)")
    p.add_argument("--focus", type=nonnegative_int, default=10000,
                   help="then designs of a run focused on the goal: coverage and a + b as "
                        "constraints, force and reach as objectives (10000; 0: none)")
    p.add_argument("--collapse", type=positive_float, default=95.0,
                   help="a design whose coverage falls below this percentage in a "
                        "robustness case (other seeds, or bootstrap clouds of a tracked "
                        "cloud's patients; a left-out patient; a 20 mm misplacement) is "
                        "flagged (95)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--det-margin", type=nonnegative_float, default=0.05,
                   help="singularity margin on |det A_r| for a covered pose (0.05)")
    p.add_argument("--force", type=positive_float, default=4.0,
                   help="target force in every direction, N (goal 4)")
    p.add_argument("--torque", type=positive_float, default=None,
                   help="joint torque of the motors, N m (default: the base's drive, 0.463)")
    p.add_argument("--no-probe", action="store_true",
                   help="the platform does not carry the TRUS probe's weight")
    p.add_argument("--region-margin", type=nonnegative_float, default=25.0, metavar="MM",
                   help="hazard check: the cloud's box widened by this, mm (25)")
    add_scheduler_argument(p, "the designs (one numba thread per worker)")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="local kernel threads (all)")
    p.add_argument("--front", default=None, metavar="FILE",
                   help="with --index: an existing front.json (no new run)")
    p.add_argument("--index", type=nonnegative_int, default=None,
                   help="save front design K as design_K.toml with its maps and Fig 12 "
                        "(from --front FILE, or after this run)")
    p.add_argument("--workspace-spacing", type=positive_float, default=None, metavar="MM",
                   help="grid spacing of the Fig 12 workspaces, mm (default: reach / 60)")
    p.add_argument("--no-robustness", action="store_true",
                   help="skip the robustness cases (the pick is then the knee's first "
                        "candidate that passes the dense hazard re-check)")
    add_quiet_argument(p)
    add_out_argument(p, "results/design", "output folder")
    p.set_defaults(func=_design)


def _design(args) -> int:
    from falcon_twin.experiments import design

    if args.designs < 1 or args.pop < 4 or args.focus < 0:
        raise ValueError(f"--designs must be >= 1, --pop >= 4 and --focus >= 0, got "
                         f"{args.designs}, {args.pop}, {args.focus}")
    if not 0 < args.collapse <= 100:
        raise ValueError(f"--collapse must be a percentage in (0, 100], got {args.collapse}")
    if not args.force > 0:
        raise ValueError(f"--force must be positive (N), got {args.force}")
    spacing = None if args.workspace_spacing is None else args.workspace_spacing * 1e-3
    if spacing is not None and not spacing > 0:
        raise ValueError(f"--workspace-spacing must be positive (mm), got {args.workspace_spacing}")
    cloud = cloud_from_args(args)
    if args.front is not None:
        if args.index is None:
            raise ValueError("--front needs --index K (the front design to save)")
        saved = design.save_front_design(args.front, args.index, cloud=cloud, seed=args.seed,
                                         spacing=spacing, out=args.out, threads=args.threads)
        from falcon_twin.optimize.design.report import describe

        print(f"front #{args.index}: " + describe(saved["row"]))
        print(f"wrote {saved['path']}, {saved['files'].get('maps')}, "
              f"{saved['files'].get('fig12')}")
        return 0
    base = args.robot
    summary = design.run_experiment(
        base, bounds=args.bounds, cloud=cloud, designs=args.designs, pop=args.pop,
        focus=args.focus, collapse=args.collapse / 100.0, seed=args.seed,
        det_margin=args.det_margin, force=args.force, torque=args.torque,
        probe=not args.no_probe, region_margin=args.region_margin * 1e-3,
        scheduler=args.scheduler, threads=args.threads, spacing=spacing,
        robustness=not args.no_robustness, progress=not args.quiet, out=args.out,
        index=args.index, stream=sys.stdout)
    sys.stdout.flush()
    return 1 if summary.get("failed") or not summary["front_size"] else 0

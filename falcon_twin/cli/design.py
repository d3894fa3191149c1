"""CLI of the designer: ``falcon-twin design`` (a Pareto front of force, coverage and size).

Millimetres and degrees in the files a person types (the bounds file) and reads; SI inside.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from falcon_twin.cli.common import (
    add_out_argument,
    add_quiet_argument,
    add_robot_argument,
    add_scheduler_argument,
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
    p.add_argument("--cloud", default=None, metavar="FILE",
                   help="tracker export (.csv or .npz, mm); default: the SYNTHETIC cloud")
    add_robot_argument(p, help="base robot: drive, c, s, phi, crank stops")
    p.add_argument("--designs", type=positive_int, default=20000,
                   help="designs evaluated (20000)")
    p.add_argument("--pop", type=positive_int, default=200, help="NSGA-II population (200)")
    p.add_argument("--focus", type=nonnegative_int, default=10000,
                   help="then designs of a run focused on the goal: coverage and a + b as "
                        "constraints, force and reach as objectives (10000; 0: none)")
    p.add_argument("--collapse", type=positive_float, default=95.0,
                   help="a design whose coverage falls below this percentage under other "
                        "seeds, a left-out patient or a 20 mm misplacement is flagged (95)")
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
                   help="save front design K as design_K.toml with its maps (needs --front, or "
                        "runs first)")
    p.add_argument("--workspace-spacing", type=positive_float, default=None, metavar="MM",
                   help="grid spacing of the Fig 12 workspaces, mm (default: reach / 60)")
    p.add_argument("--no-robustness", action="store_true", help="skip the robustness checks")
    add_quiet_argument(p)
    add_out_argument(p, "results/design", "output folder")
    p.set_defaults(func=_design)


def _designer(args, space, xyz, label, orientations=None):
    from falcon_twin.optimize.design.problem import Designer, Settings

    settings = Settings(det_margin=args.det_margin, f_target=args.force, tau_max=args.torque,
                        region_margin=args.region_margin * 1e-3)
    client = None
    if args.scheduler:
        from falcon_twin.optimize.distributed import connect

        client = connect(args.scheduler)
    return Designer(space, xyz, settings, client=client, seed=args.seed,
                    orientations=orientations), client


def _design(args) -> int:
    from dataclasses import replace

    from falcon_twin.data import load_cloud, synthetic_cloud, to_base_frame
    from falcon_twin.optimize.design import report
    from falcon_twin.optimize.design.space import load_space
    from falcon_twin.optimize.kernel import set_threads

    if args.designs < 1 or args.pop < 4 or args.focus < 0:
        raise ValueError(f"--designs must be >= 1, --pop >= 4 and --focus >= 0, got "
                         f"{args.designs}, {args.pop}, {args.focus}")
    if not 0 < args.collapse <= 100:
        raise ValueError(f"--collapse must be a percentage in (0, 100], got {args.collapse}")
    if not args.force > 0:
        raise ValueError(f"--force must be positive (N), got {args.force}")
    set_threads(args.threads)
    spacing = None if args.workspace_spacing is None else args.workspace_spacing * 1e-3
    if spacing is not None and not spacing > 0:
        raise ValueError(f"--workspace-spacing must be positive (mm), got {args.workspace_spacing}")
    cloud = synthetic_cloud() if args.cloud is None else load_cloud(args.cloud)
    xyz, R = to_base_frame(cloud)
    out = Path(args.out)
    if args.front is not None:
        if args.index is None:
            raise ValueError("--front needs --index K (the front design to save)")
        from dataclasses import fields

        from falcon_twin.optimize.design.problem import Designer, Settings

        space, rows, saved = report.load_front(args.front)
        if not 0 <= args.index < len(rows):
            raise ValueError(f"--index {args.index} is not on the front (0..{len(rows) - 1})")
        # the front's own settings (margins, motors, target), not this command line's
        kw = {f.name: saved[f.name] for f in fields(Settings) if f.name in saved}
        kw["gravity"] = tuple(kw.get("gravity", (0.0, 0.0, -9.81)))
        designer = Designer(space, xyz, Settings(**kw), seed=args.seed)
        x = report.row_vector(space, rows[args.index])
        params = report.save_design(space, x, out / f"design_{args.index}.toml",
                                    name=f"design-{args.index}")
        files = report._figures(out, space, designer, params, xyz, f"design_{args.index}",
                                spacing)
        row = designer.evaluate_params(params)
        print(f"front #{args.index}: " + report.describe(row))
        print(f"wrote {out / f'design_{args.index}.toml'}, {files.get('maps')}, "
              f"{files.get('fig12')}")
        return 0
    base = args.robot
    space = load_space(args.bounds, base=base)
    if args.no_probe:
        space = replace(space, rules=replace(space.rules, probe=False))
    designer, client = _designer(args, space, xyz, cloud.label(), R)
    print(cloud.label())
    print(f"design space: {', '.join(space.names)}; motors {designer.tau_max:.3f} N m at the "
          f"joint; {'with' if space.rules.probe else 'without'} the probe's weight")
    summary = report.run_designer(space, xyz, designer, out, n_designs=args.designs,
                                  pop_size=args.pop, seed=args.seed,
                                  progress=not args.quiet,
                                  robust=not args.no_robustness, cloud_label=cloud.label(),
                                  focus=args.focus, collapse=args.collapse / 100.0,
                                  spacing=spacing)
    if args.index is not None:
        space2, rows, _ = report.load_front(out / "front.json")
        if not 0 <= args.index < len(rows):
            raise ValueError(f"--index {args.index} is not on the front (0..{len(rows) - 1})")
        report.save_design(space2, report.row_vector(space2, rows[args.index]),
                           out / f"design_{args.index}.toml", name=f"design-{args.index}")
        print(f"wrote {out / f'design_{args.index}.toml'}")
    if client is not None:
        client.close()
    sys.stdout.flush()
    return 0 if summary["front_size"] else 1

"""CLI of the data and optimisation area: ``cloud`` (generate, info, plot) and ``optimize``.

Millimetres on the command line and in the files a person reads; SI inside.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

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

_MM = 1e-3


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("cloud", help="biopsy pose clouds: generate the synthetic one, info, plot")
    csub = p.add_subparsers(dest="cloud_command", metavar="ACTION", required=True)
    q = csub.add_parser("generate", help="write the SYNTHETIC cloud to a .csv or .npz file")
    q.add_argument("out", help="output file (.csv or .npz)")
    q.add_argument("--seed", type=nonnegative_int, default=2017)
    q.add_argument("--poses", type=positive_int, default=10954)
    q.add_argument("--patients", type=positive_int, default=22)
    q.set_defaults(func=_cloud_generate)
    q = csub.add_parser("info", help="print size, mean frame (eq 4) and base-frame extents")
    add_cloud_argument(q)
    q.set_defaults(func=_cloud_info)
    q = csub.add_parser("plot", help="draw the cloud with probe axes and the average frame "
                                     "(Fig 3)")
    add_cloud_argument(q)
    q.add_argument("--patient", type=nonnegative_int, default=None,
                   help="one patient (default: all)")
    q.add_argument("--every", type=positive_int, default=8,
                   help="draw the axes of every k-th pose")
    q.add_argument("--color", default="patient", choices=("patient", "exam_time"),
                   help="colour the poses by patient (default) or by the time within each "
                        "patient's exam")
    add_out_argument(q, "results/cloud", "folder of cloud.png")
    q.set_defaults(func=_cloud_plot)

    p = sub.add_parser("optimize", help="Algorithm 1 (faithful) and the well-posed optimisation "
                                        "on a pose cloud")
    p.add_argument("--grid", default="table2",
                   help="table2, table3 or a grid file (.toml/.json, mm); default table2")
    p.add_argument("--mode", choices=("faithful", "wellposed", "both"), default="both",
                   help="selection rule(s); both share one grid pass (default both)")
    add_cloud_argument(p)
    add_robot_argument(p, role="base robot: c, s, phi and joint ranges are kept")
    p.add_argument("--joint-limits", action=argparse.BooleanOptionalAction, default=None,
                   help="count a point only inside the base robot's joint ranges; default: "
                        "off in faithful mode (Algorithm 1 as the thesis states it: the "
                        "inverse model exists for every leg), on in well-posed mode")
    p.add_argument("--refine", type=nonnegative_int, default=1,
                   help="refinement steps around the faithful winner (section 4.4; default 1)")
    p.add_argument("--coverage", type=positive_float, default=99.0,
                   help="well-posed: minimum good points, percent of the cloud (default 99)")
    p.add_argument("--det-margin", type=nonnegative_float, default=0.05,
                   help="well-posed: singularity margin on |det A_r| (default 0.05)")
    p.add_argument("--top-k", type=positive_int, default=3,
                   help="grid sets to polish (default 3)")
    p.add_argument("--maxiter", type=positive_int, default=40,
                   help="differential evolution generations per polish (default 40)")
    add_scheduler_argument(p, "the grid")
    p.add_argument("--threads", type=positive_int, default=None,
                   help="kernel threads (default: all)")
    add_out_argument(p, "results/optimize", "output folder")
    add_quiet_argument(p)
    p.add_argument("--no-workspace", action="store_true",
                   help="skip the workspace extents and Fig 12 in the report")
    p.set_defaults(func=_optimize)


def _cloud_generate(args) -> int:
    from falcon_twin.data import save_cloud, synthetic_cloud

    cloud = synthetic_cloud(seed=args.seed, n_poses=args.poses, n_patients=args.patients)
    path = save_cloud(cloud, args.out)
    print(f"wrote {path}: {cloud.label()}")
    return 0


def _cloud_info(args) -> int:
    from falcon_twin.data import average_frame, base_frame, to_base_frame

    cloud = cloud_from_args(args)
    avg = average_frame(cloud)
    xyz, _ = to_base_frame(cloud, base_frame(cloud))
    print(cloud.label())
    if cloud.time_issues:
        print(f"{len(cloud.time_issues)} rows with a duplicated or decreasing time within "
              "their patient (kept; --strict-cloud refuses them):")
        for line in cloud.time_issues:
            print(f"  {line}")
    print("mean position (tracker frame) [mm]: "
          + ", ".join(f"{v / _MM:.2f}" for v in avg.origin))
    print("mean orientation (eq 4) [eta, eps_x, eps_y, eps_z]: "
          + ", ".join(f"{v:.6f}" for v in avg.quaternion))
    for i, axis in enumerate("xyz"):
        lo, hi = xyz[:, i].min() / _MM, xyz[:, i].max() / _MM
        print(f"base frame {axis}: [{lo:.1f}, {hi:.1f}] mm (std {xyz[:, i].std() / _MM:.1f})")
    return 0


def _cloud_plot(args) -> int:
    from falcon_twin.data.plot import plot_cloud

    cloud = cloud_from_args(args)
    path = plot_cloud(cloud, Path(args.out) / "cloud.png", patient=args.patient, every=args.every,
                      color_by=args.color)
    print(f"wrote {path}")
    return 0


def _optimize(args) -> int:
    from falcon_twin.experiments.optimize import format_report, run_experiment
    from falcon_twin.optimize import resolve_grid

    if not 0 < args.coverage <= 100:
        raise ValueError(f"--coverage must be a percentage in (0, 100], got {args.coverage}")
    base = args.robot
    grid = resolve_grid(args.grid)
    result = run_experiment(
        base, grid, cloud_from_args(args), mode=args.mode, joint_limits=args.joint_limits,
        refine=args.refine, coverage=args.coverage / 100.0, det_margin=args.det_margin,
        top_k=args.top_k, maxiter=args.maxiter, scheduler=args.scheduler,
        threads=args.threads, out=args.out, progress=not args.quiet,
        workspace=not args.no_workspace, stream=sys.stdout)
    print(format_report(result))
    sys.stdout.flush()
    return 0

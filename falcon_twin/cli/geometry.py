"""CLI of the foundation: ``ik``, ``fk``, ``params``, ``workspace``, and the main job ``demo``.

Millimetres and degrees on the command line; SI inside.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from falcon_twin import kinematics
from falcon_twin.cli.common import (
    add_out_argument,
    add_quiet_argument,
    add_robot_argument,
    finite_float,
    positive_float,
    robot,
    robots,
)
from falcon_twin.params import FalconParams


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("ik", help="inverse geometry: platform position (mm) -> joint angles (deg)")
    # one positional per value: argparse on Python 3.11 cannot format a tuple metavar
    for axis in "xyz":
        p.add_argument(axis, type=finite_float, help=f"platform {axis}, mm")
    add_robot_argument(p)
    p.add_argument("--no-limits", action="store_true", help="do not check the joint limits")
    p.set_defaults(func=_ik)

    p = sub.add_parser("fk", help="forward geometry: actuated angles (deg) -> position (mm)")
    for k in (1, 2, 3):
        p.add_argument(f"t{k}", type=finite_float, help=f"theta1 of leg {k}, degrees")
    add_robot_argument(p)
    p.set_defaults(func=_fk)

    p = sub.add_parser("params", help="show or write a parameter set")
    psub = p.add_subparsers(dest="params_command", metavar="ACTION", required=True)
    q = psub.add_parser("show", help="print a preset or file as TOML (mm, deg)")
    q.add_argument("robot", type=robot, metavar="PRESET_OR_FILE",
                   help="preset name or parameter file (TOML or JSON)")
    q.set_defaults(func=_params_show)
    q = psub.add_parser("write", help="write a preset to a TOML file (mm, deg)")
    q.add_argument("robot", type=robot, metavar="PRESET_OR_FILE",
                   help="preset name or parameter file (TOML or JSON)")
    q.add_argument("file", help="output TOML file")
    q.set_defaults(func=_params_write)

    p = sub.add_parser("workspace", help="plot and print the usable workspace of designs")
    add_robot_argument(p, None, repeatable=True, shown="original and optimized",
                       role="robot to include")
    add_out_argument(p, "results/workspace", "folder of workspace.png")
    p.add_argument("--spacing", type=positive_float, default=None, metavar="MM",
                   help="grid spacing in mm (default: reach / 60)")
    p.set_defaults(func=_workspace)

    p = sub.add_parser(
        "demo", help="the main headless job: the thesis's Fig 19 ellipse experiment",
        description="The original Falcon under P, PD and PID force control, then the optimized "
                    "robot, on the MuJoCo simulator; prints RMSE and lag, writes plots and data.")
    add_out_argument(p, "results/ellipse")
    add_quiet_argument(p)
    p.set_defaults(func=_demo)


def _ik(args) -> int:
    params = args.robot
    mm = [args.x, args.y, args.z]
    xyz = np.array(mm) * 1e-3
    res = kinematics.inverse_point(params, xyz, check_limits=not args.no_limits)
    print(f"robot {params.name}, platform at ({', '.join(f'{v:g}' for v in mm)}) mm")
    for label, values in (("theta1", res.theta1), ("theta2", res.theta2), ("theta3", res.theta3)):
        print(f"  {label} [deg]: " + "  ".join(f"{v:9.4f}" for v in np.degrees(values)))
    return 0


def _fk(args) -> int:
    params = args.robot
    deg = [args.t1, args.t2, args.t3]
    xyz = kinematics.forward_point(params, np.radians(deg))
    print(f"robot {params.name}, theta1 = ({', '.join(f'{v:g}' for v in deg)}) deg")
    print("  platform [mm]: " + "  ".join(f"{v:10.5f}" for v in xyz * 1e3))
    return 0


def _params_show(args) -> int:
    print(args.robot.to_toml(), end="")
    return 0


def _params_write(args) -> int:
    path = args.robot.save(args.file)
    print(f"wrote {path}")
    return 0


def workspace_report(designs: list[FalconParams], out: str | Path, spacing_mm=None) -> str:
    """Sample, plot and describe the usable workspaces of ``designs``; returns the text."""
    from falcon_twin import workspace
    from falcon_twin.plots.workspace import plot_workspaces

    spacing = None if spacing_mm is None else spacing_mm * 1e-3
    sampled = [workspace.sample(p, spacing=spacing) for p in designs]
    path = plot_workspaces(sampled, out)
    lines = [f"usable workspace extents [mm] (plot: {path})"]
    for ws in sampled:
        ext = ws.extents()
        ours = "  ".join(f"{k} [{v[0] * 1e3:7.1f}, {v[1] * 1e3:7.1f}]" for k, v in ext.items())
        lines.append(f"  {ws.params.name:10s} ours:   {ours}   volume {ws.volume * 1e3:.2f} L, "
                     f"home z {ws.home[2] * 1e3:.1f}")
        thesis = workspace.THESIS_FIG12_EXTENTS.get(ws.params.name)
        if thesis:
            th = "  ".join(f"{k} [{v[0] * 1e3:7.1f}, {v[1] * 1e3:7.1f}]" for k, v in thesis.items())
            lines.append(f"  {'':10s} thesis: {th}   (Fig 12b, section 4.4)")
    return "\n".join(lines)


def _workspace(args) -> int:
    print(workspace_report(robots(args.robot), Path(args.out) / "workspace.png", args.spacing))
    return 0


def _demo(args) -> int:
    from falcon_twin.experiments.ellipse import demo

    return demo(args.out, progress=not args.quiet)

"""CLI of the model area: ``model write`` (the presets' MJCF into models/) and ``model show``.

Millimetres, degrees and grams where a person reads them; SI inside.
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from falcon_twin import workspace
from falcon_twin.cli.common import positive_float, robot
from falcon_twin.params import PRESETS


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="generated MuJoCo models: write the presets' MJCF, show one")
    msub = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    q = msub.add_parser("write", help="write <preset>.xml of every preset (the models/ folder)")
    q.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default: the checkout's models/; required for an "
                        "installed package)")
    q.add_argument("--robot", action="append", choices=sorted(PRESETS), default=None,
                   metavar="PRESET",
                   help=f"only this preset ({', '.join(sorted(PRESETS))}; repeatable; "
                        "default all)")
    q.set_defaults(func=_write)
    q = msub.add_parser("show", help="DOF, constraints, masses and workspace of a model")
    q.add_argument("robot", type=robot, metavar="PRESET_OR_FILE",
                   help="preset name or parameter file (TOML or JSON, mm and degrees)")
    q.add_argument("--mass-model", default="realistic", choices=["realistic", "lumped"])
    q.add_argument("--probe", action="store_true", help="with the TRUS probe (thesis 5.1)")
    q.add_argument("--spacing", type=positive_float, default=None, metavar="MM",
                   help="workspace grid spacing in mm (default: reach / 40)")
    q.set_defaults(func=_show)


def _write(args: argparse.Namespace) -> int:
    from falcon_twin.model.files import write_models

    for path in write_models(args.out, args.robot):
        print(f"wrote {path}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from falcon_twin.model import ModelIndex, build, home_pose, loop_jacobian, mobility, names

    params = args.robot
    model = build(params, args.mass_model, args.probe).compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    pose = home_pose(params)
    rows = loop_jacobian(model, data)
    rank = int(np.linalg.matrix_rank(rows, tol=1e-9 * np.linalg.norm(rows, 2)))
    idx = ModelIndex.of(model)
    print(f"model {params.name}"
          f" ({args.mass_model} masses{', probe' if args.probe else ''})")
    print(f"  joints {model.njnt}, nq {model.nq}, nv {model.nv}; "
          f"DOF left by the loops: {mobility(model, data)}")
    print(f"  constraints: {model.neq} site connects, {rows.shape[0]} equality rows of rank "
          f"{rank}; solref {model.eq_solref[0].tolist()}, solimp {model.eq_solimp[0, :2].tolist()}")
    print(f"  physics: timestep {model.opt.timestep * 1e3:g} ms, "
          f"{mujoco.mjtIntegrator(model.opt.integrator).name[6:].lower()}, "
          f"{mujoco.mjtSolver(model.opt.solver).name[6:].lower()}")
    xyz = ", ".join(f"{v * 1e3:.2f}" for v in pose.xyz)
    print(f"  home ({xyz}) mm: theta1 {np.degrees(pose.theta1).round(2).tolist()} deg, "
          f"det A_r {pose.det_Ar:.3f}")
    print("  masses (g):")
    for b in range(1, model.nbody):
        print(f"    {model.body(b).name:10s} {model.body_mass[b] * 1e3:9.4f}")
    moving = model.body_subtreemass[0]
    plat = model.body_subtreemass[idx.platform_body]
    print(f"    total {moving * 1e3:.2f} g, platform subtree {plat * 1e3:.2f} g")
    reach = params.a + params.b + 2 * params.d + abs(params.r - params.c)
    spacing = reach / 40 if args.spacing is None else args.spacing * 1e-3
    ext = workspace.extents(params, spacing=spacing)
    print(f"  usable workspace extents (mm, grid {spacing * 1e3:.1f} mm): " + ", ".join(
        f"{k} [{lo * 1e3:.0f}, {hi * 1e3:.0f}]" for k, (lo, hi) in ext.items()))
    return 0

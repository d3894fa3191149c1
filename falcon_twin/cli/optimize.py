"""CLI of the data and optimisation area: ``cloud`` (generate, info, plot) and ``optimize``.

Millimetres on the command line and in the files a person reads; SI inside.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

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

_MM = 1e-3


def _add_cloud_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cloud", default=None, metavar="FILE",
                   help="tracker export (.csv or .npz, positions in mm); default: the SYNTHETIC "
                        "cloud (falcon_twin.data.synthetic, 22 patients, 10,954 poses)")
    p.add_argument("--strict-cloud", action="store_true",
                   help="refuse a cloud with duplicated or decreasing times within a patient "
                        "(default: load it and list those rows in a warning)")


def _load_cloud(args):
    from falcon_twin.data import load_cloud, synthetic_cloud

    return (synthetic_cloud() if args.cloud is None
            else load_cloud(args.cloud, strict=args.strict_cloud))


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
    _add_cloud_argument(q)
    q.set_defaults(func=_cloud_info)
    q = csub.add_parser("plot", help="draw the cloud with probe axes and the average frame "
                                     "(Fig 3)")
    _add_cloud_argument(q)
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
    _add_cloud_argument(p)
    add_robot_argument(p, help="base robot: c, s, phi and joint ranges are kept")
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

    cloud = _load_cloud(args)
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

    cloud = _load_cloud(args)
    path = plot_cloud(cloud, Path(args.out) / "cloud.png", patient=args.patient, every=args.every,
                      color_by=args.color)
    print(f"wrote {path}")
    return 0


def _optimize(args) -> int:
    from falcon_twin.data import design_cloud
    from falcon_twin.optimize import grid_search, refine_grid, resolve_grid
    from falcon_twin.optimize.kernel import set_threads
    from falcon_twin.optimize.plots import plot_by_parameter
    from falcon_twin.optimize.report import (
        THESIS_OPTIMUM_Z,
        design_row,
        format_rows,
        thesis_optimum,
        write_report,
    )
    from falcon_twin.optimize.wellposed import wellposed_optimize

    if not 0 < args.coverage <= 100:
        raise ValueError(f"--coverage must be a percentage in (0, 100], got {args.coverage}")
    set_threads(args.threads)
    base = args.robot
    grid = resolve_grid(args.grid)
    cloud = _load_cloud(args)
    # The searches get the cloud with its probe orientations (DesignCloud); xyz for the rest.
    dcloud = design_cloud(cloud)
    xyz = np.asarray(dcloud)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    client = None
    if args.scheduler:
        from falcon_twin.optimize.distributed import connect

        client = connect(args.scheduler)
    coverage = args.coverage / 100.0
    print(cloud.label())
    print(grid.describe() + f" x {len(xyz):,} points = {grid.size * len(xyz):.3g} evaluations")
    kw = dict(coverage=coverage, det_margin=args.det_margin, progress=not args.quiet,
              client=client, cloud_label=cloud.label())
    # Joint ranges: off in faithful mode, on in well-posed mode, unless --[no-]joint-limits.
    limits = {"faithful": False if args.joint_limits is None else args.joint_limits,
              "wellposed": True if args.joint_limits is None else args.joint_limits}
    passes: dict = {}
    summary: dict = {"cloud": cloud.label(), "grid": grid.describe(), "base": base.name,
                     "grid_seconds": {}, "joint_limits": {}}
    for m in ("wellposed", "faithful"):
        if args.mode not in (m, "both"):
            continue
        shared = [r for r in passes.values() if r.joint_limits == limits[m]]
        if shared and m == "faithful":  # the well-posed pass holds the faithful quantities
            passes[m] = shared[0]
        else:
            t0 = time.perf_counter()
            passes[m] = grid_search(base, grid, dcloud, mode=m, joint_limits=limits[m], **kw)
            dt = time.perf_counter() - t0
            summary["grid_seconds"][m] = dt
            print(f"grid pass ({m}, joint ranges {'on' if limits[m] else 'off'}): {dt:.2f} s "
                  f"({grid.size * len(xyz) / dt:.3g} evaluations/s)")
        summary["joint_limits"][m] = limits[m]
        passes[m].save(out / f"{grid.name}_{m}.npz")
    rows = [design_row("original", base, THESIS_OPTIMUM_Z, xyz, det_margin=args.det_margin,
                       workspace=not args.no_workspace),
            design_row("thesis optimum", thesis_optimum(base), THESIS_OPTIMUM_Z, xyz,
                       det_margin=args.det_margin, workspace=not args.no_workspace)]
    rows[0]["label"] = f"{base.name} (z=100)"
    if args.mode in ("faithful", "both"):
        res = passes["faithful"]
        fig = plot_by_parameter(res, out / f"fig10_{grid.name}_faithful.png", mode="faithful")
        stages = [res]
        for i in range(args.refine):
            prev = stages[-1]
            k = prev.best_index("faithful")
            g = refine_grid(prev.grid, prev.grid.point(k), name=f"{grid.name}-r{i + 1}")
            stages.append(grid_search(base, g, xyz, mode="faithful",
                                      joint_limits=limits["faithful"],
                                      **{**kw, "progress": False}))
            plot_by_parameter(stages[-1], out / f"fig11_{g.name}_faithful.png",
                              mode="faithful")
        best = max(stages, key=lambda s: float(s.mean_w.ravel()[s.best_index("faithful")]))
        k = best.best_index("faithful")
        winner = best.params(k, name=f"faithful-{grid.name}")
        z = best.grid.point(k)["z"]
        winner.save(out / "faithful_winner.toml")
        summary["faithful"] = {**best.summary(k), "stage": best.grid.name,
                               "stages": [s.summary(s.best_index("faithful")) for s in stages]}
        rows.append(design_row("faithful winner", winner, z, xyz, det_margin=args.det_margin,
                               workspace=not args.no_workspace))
        print(f"faithful winner ({best.grid.name}): " + _describe(summary["faithful"]))
        print(f"  wrote {out / 'faithful_winner.toml'} and {fig}")
    if args.mode in ("wellposed", "both"):
        res = passes["wellposed"]
        fig = plot_by_parameter(res, out / f"fig10_{grid.name}_wellposed.png",
                                mode="wellposed")
        wp = wellposed_optimize(base, xyz, grid, search=res, top_k=args.top_k,
                                maxiter=args.maxiter)
        winner = wp.params(name=f"wellposed-{grid.name}")
        winner.save(out / "wellposed_winner.toml")
        b = wp.best
        summary["wellposed"] = {
            "grid_best": res.summary(res.best_index("wellposed")),
            "polished": [{"start_mm": {k: v / _MM for k, v in p.start.items()},
                          "x_mm": {k: v / _MM for k, v in p.x.items()},
                          "start": p.start_details._asdict(), "end": p.details._asdict(),
                          "nfev": p.nfev, "message": p.message} for p in wp.polished],
            "winner_mm": {k: v / _MM for k, v in b.x.items()},
        }
        rows.append(design_row("well-posed winner", winner, wp.z, xyz,
                               det_margin=args.det_margin, workspace=not args.no_workspace))
        print("well-posed grid best: " + _describe(summary["wellposed"]["grid_best"]))
        print("well-posed polished: " + ", ".join(f"{k}={v / _MM:.2f}" for k, v in b.x.items())
              + f" mm; mean 1/cond {b.details.mean_inv_cond:.4f}, good {b.details.good}")
        print(f"  wrote {out / 'wellposed_winner.toml'} and {fig}")
    header = (f"{cloud.label()}\n{grid.describe()}; coverage {coverage:.2%}, det margin "
              f"{args.det_margin}; thesis: optimum reached 10938 of 10954 (99.85%) of its "
              "(unpublished) cloud; Fig 12 extents x, y [-150, 150] mm, z [0, 250] mm")
    write_report(rows, out / "report.json", header=header)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print()
    print(format_rows(rows))
    spaces, clouds = [], []
    for i, r in enumerate(rows):
        if "_workspace" not in r:
            continue
        # Names the workspace plot knows draw the thesis's Fig 12 extents beside them.
        name = {0: "original", 1: "optimized"}.get(i, r["label"])
        ws = r["_workspace"]
        spaces.append(dataclasses.replace(ws, params=ws.params.replace(name=name)))
        clouds.append(xyz + np.array([0.0, 0.0, r["z_mm"] * _MM]))  # Algorithm 1 line 9
    if spaces:
        from falcon_twin.plots.workspace import plot_workspaces

        fig12 = plot_workspaces(spaces, out / "fig12_workspaces.png", clouds=clouds)
        print(f"wrote {fig12} (thesis Fig 12 extents dashed)")
    from falcon_twin.experiments.results import write_index

    write_index(out, title=f"optimize: {grid.describe()}", metrics=summary,
                tables={"designs": [{k: v for k, v in r.items() if not k.startswith("_")}
                                    for r in rows]})
    print(f"wrote {out / 'report.json'}, {out / 'report.txt'}, {out / 'summary.json'}, "
          f"{out / 'index.html'}")
    if client is not None:
        client.close()
    sys.stdout.flush()
    return 0


def _describe(s: dict) -> str:
    lengths = ", ".join(f"{n}={s[n + '_mm']:g}" for n in ("a", "b", "d", "r", "pv0", "z"))
    text = f"{lengths} mm; reached {s['reached']} ({s['reached_fraction']:.2%}), mean w " \
           f"{s['mean_w']:.4g}"
    if "good" in s:
        text += f"; good {s['good']}, mean 1/cond {s['mean_inv_cond']:.4f}, " \
                f"min |det A_r| {s['min_abs_det_Ar']:.3g}"
    return text

"""The optimisation experiment (``falcon-twin optimize``): Algorithm 1 as the thesis states it
(faithful) and the well-posed optimisation on a pose cloud, side by side with the original robot
and the thesis's reported optimum.

:func:`run_experiment` runs the grid pass (one pass serves both modes when their joint-range
settings agree), the faithful refinement steps around the winner (section 4.4) and the
well-posed polish (:func:`falcon_twin.optimize.wellposed.wellposed_optimize`), and writes the
results folder: ``<grid>_<mode>.npz`` (the grid passes), ``faithful_winner.toml`` and
``wellposed_winner.toml`` (FalconParams files), Fig 10/11 per parameter
(``fig10_<grid>_<mode>.png``, ``fig11_<grid>-r<k>_faithful.png``), ``report.json`` and
``report.txt`` (:func:`falcon_twin.optimize.report.write_report`), ``summary.json``, Fig 12
(``fig12_workspaces.png``) and ``index.html``. :func:`format_report` is the table the command
prints.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from falcon_twin.data import design_cloud, synthetic_cloud
from falcon_twin.experiments.results import write_index, write_json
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
from falcon_twin.params import FalconParams
from falcon_twin.plots.workspace import plot_workspaces

__all__ = ["MODES", "run_experiment", "format_report", "describe"]

MODES = ("faithful", "wellposed", "both")
_MM = 1e-3


def run_experiment(
    base: FalconParams,
    grid="table2",
    cloud=None,
    *,
    mode: str = "both",
    joint_limits: bool | None = None,
    refine: int = 1,
    coverage: float = 0.99,
    det_margin: float = 0.05,
    top_k: int = 3,
    maxiter: int = 40,
    scheduler: str | None = None,
    threads: int | None = None,
    out: str | Path = "results/optimize",
    progress: bool = True,
    workspace: bool = True,
    stream=None,
) -> dict:
    """Run the optimisation of ``base`` (its c, s, phi and joint ranges are kept) over
    ``grid`` (``"table2"``, ``"table3"``, a grid file or a Grid:
    :func:`falcon_twin.optimize.resolve_grid`) on ``cloud`` (a PoseCloud; None: the SYNTHETIC
    cloud) in ``mode`` ``"faithful"``, ``"wellposed"`` or ``"both"``; write the results folder
    ``out`` and return ``{"summary", "rows", "out", "fig12"}``: the summary written to
    ``summary.json``, the report's rows (one per design: the base robot, the thesis optimum and
    each winner; lengths in mm), the folder and Fig 12's path (None without ``workspace``).

    ``joint_limits``: count a point only inside the base robot's joint ranges (None: off in
    faithful mode, Algorithm 1 as the thesis states it, on in well-posed mode). ``refine``:
    refinement steps around the faithful winner. ``coverage`` (fraction of the cloud) and
    ``det_margin`` (on ``|det A_r|``): the well-posed constraint and singularity margin.
    ``top_k`` grid sets are polished with ``maxiter`` differential evolution generations each.
    ``scheduler``: a Dask scheduler address the grid runs on; ``threads``: kernel threads (None:
    all). Progress lines (the cloud, the grid, each pass's time, the winners) go to ``stream``
    (a text file; None: silent)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if not 0 < coverage <= 1:
        raise ValueError(f"coverage must be a fraction in (0, 1], got {coverage}")
    if refine < 0:
        raise ValueError(f"refine must be >= 0, got {refine}")

    def say(*lines: str) -> None:
        if stream is not None:
            for line in lines:
                print(line, file=stream)

    set_threads(threads)
    grid = resolve_grid(grid)
    cloud = synthetic_cloud() if cloud is None else cloud
    # The searches get the cloud with its probe orientations (DesignCloud); xyz for the rest.
    dcloud = design_cloud(cloud)
    xyz = np.asarray(dcloud)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    client = None
    if scheduler:
        from falcon_twin.optimize.distributed import connect  # deferred: dask

        client = connect(scheduler)
    try:
        say(cloud.label(),
            grid.describe() + f" x {len(xyz):,} points = {grid.size * len(xyz):.3g} evaluations")
        kw = dict(coverage=coverage, det_margin=det_margin, progress=progress, client=client,
                  cloud_label=cloud.label())
        # Joint ranges: off in faithful mode, on in well-posed mode, unless given.
        limits = {"faithful": False if joint_limits is None else joint_limits,
                  "wellposed": True if joint_limits is None else joint_limits}
        passes: dict = {}
        summary: dict = {"cloud": cloud.label(), "grid": grid.describe(), "base": base.name,
                         "grid_seconds": {}, "joint_limits": {}}
        for m in ("wellposed", "faithful"):
            if mode not in (m, "both"):
                continue
            shared = [r for r in passes.values() if r.joint_limits == limits[m]]
            if shared and m == "faithful":  # the well-posed pass holds the faithful quantities
                passes[m] = shared[0]
            else:
                t0 = time.perf_counter()
                passes[m] = grid_search(base, grid, dcloud, mode=m, joint_limits=limits[m],
                                        **kw)
                dt = time.perf_counter() - t0
                summary["grid_seconds"][m] = dt
                say(f"grid pass ({m}, joint ranges {'on' if limits[m] else 'off'}): {dt:.2f} s "
                    f"({grid.size * len(xyz) / dt:.3g} evaluations/s)")
            summary["joint_limits"][m] = limits[m]
            passes[m].save(out / f"{grid.name}_{m}.npz")
        rows = [design_row("original", base, THESIS_OPTIMUM_Z, xyz, det_margin=det_margin,
                           workspace=workspace),
                design_row("thesis optimum", thesis_optimum(base), THESIS_OPTIMUM_Z, xyz,
                           det_margin=det_margin, workspace=workspace)]
        rows[0]["label"] = f"{base.name} (z=100)"
        if mode in ("faithful", "both"):
            res = passes["faithful"]
            fig = plot_by_parameter(res, out / f"fig10_{grid.name}_faithful.png",
                                    mode="faithful")
            stages = [res]
            for i in range(refine):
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
                                   "stages": [s.summary(s.best_index("faithful"))
                                              for s in stages]}
            rows.append(design_row("faithful winner", winner, z, xyz, det_margin=det_margin,
                                   workspace=workspace))
            say(f"faithful winner ({best.grid.name}): " + describe(summary["faithful"]),
                f"  wrote {out / 'faithful_winner.toml'} and {fig}")
        if mode in ("wellposed", "both"):
            res = passes["wellposed"]
            fig = plot_by_parameter(res, out / f"fig10_{grid.name}_wellposed.png",
                                    mode="wellposed")
            wp = wellposed_optimize(base, xyz, grid, search=res, top_k=top_k, maxiter=maxiter)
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
                                   det_margin=det_margin, workspace=workspace))
            say("well-posed grid best: " + describe(summary["wellposed"]["grid_best"]),
                "well-posed polished: " + ", ".join(f"{k}={v / _MM:.2f}" for k, v in b.x.items())
                + f" mm; mean 1/cond {b.details.mean_inv_cond:.4f}, good {b.details.good}",
                f"  wrote {out / 'wellposed_winner.toml'} and {fig}")
    finally:
        if client is not None:
            client.close()
    header = (f"{cloud.label()}\n{grid.describe()}; coverage {coverage:.2%}, det margin "
              f"{det_margin}; thesis: optimum reached 10938 of 10954 (99.85%) of its "
              "(unpublished) cloud; Fig 12 extents x, y [-150, 150] mm, z [0, 250] mm")
    write_report(rows, out / "report.json", header=header)
    write_json(out / "summary.json", summary)
    spaces, clouds = [], []
    for i, r in enumerate(rows):
        if "_workspace" not in r:
            continue
        # Names the workspace plot knows draw the thesis's Fig 12 extents beside them.
        name = {0: "original", 1: "optimized"}.get(i, r["label"])
        ws = r["_workspace"]
        spaces.append(dataclasses.replace(ws, params=ws.params.replace(name=name)))
        clouds.append(xyz + np.array([0.0, 0.0, r["z_mm"] * _MM]))  # Algorithm 1 line 9
    fig12 = None
    if spaces:
        fig12 = plot_workspaces(spaces, out / "fig12_workspaces.png", clouds=clouds)
    write_index(out, title=f"optimize: {grid.describe()}", metrics=summary,
                tables={"designs": [{k: v for k, v in r.items() if not k.startswith("_")}
                                    for r in rows]})
    return {"summary": summary, "rows": rows, "out": out, "fig12": fig12}


def format_report(result: dict) -> str:
    """The side-by-side table of :func:`run_experiment`'s designs and the files it wrote."""
    out = result["out"]
    lines = ["", format_rows(result["rows"])]
    if result["fig12"] is not None:
        lines.append(f"wrote {result['fig12']} (thesis Fig 12 extents dashed)")
    lines.append(f"wrote {out / 'report.json'}, {out / 'report.txt'}, {out / 'summary.json'}, "
                 f"{out / 'index.html'}")
    return "\n".join(lines)


def describe(s: dict) -> str:
    """One line of a search summary: lengths (mm), points reached, mean eq 44 and, for the
    well-posed mode, good points, mean ``1/cond`` and the smallest ``|det A_r|``."""
    lengths = ", ".join(f"{n}={s[n + '_mm']:g}" for n in ("a", "b", "d", "r", "pv0", "z"))
    text = f"{lengths} mm; reached {s['reached']} ({s['reached_fraction']:.2%}), mean w " \
           f"{s['mean_w']:.4g}"
    if "good" in s:
        text += f"; good {s['good']}, mean 1/cond {s['mean_inv_cond']:.4f}, " \
                f"min |det A_r| {s['min_abs_det_Ar']:.3g}"
    return text

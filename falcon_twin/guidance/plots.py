"""Figures of the guidance experiment: probe paths over the plan, error per target.

Headless (Agg). Inputs are :class:`~falcon_twin.guidance.run.PlanRun` objects; lengths in mm.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon_twin.regions import HalfSpace, Sphere  # noqa: E402

__all__ = ["plot_paths", "plot_errors"]

_COLORS = {"transparent": "tab:gray", "guidance": "tab:blue", "hold": "tab:green",
           "forbidden": "tab:red"}
# (horizontal axis, vertical axis) of the two projections
_VIEWS = ((0, 2, "x (mm)", "z (mm, probe axis)"), (0, 1, "x (mm)", "y (mm)"))


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _draw_regions(ax, regions, i: int, j: int) -> None:
    for r in regions:
        if isinstance(r, Sphere):
            c = r.center * 1e3
            ax.add_patch(plt.Circle((c[i], c[j]), r.radius * 1e3, color="tab:red", alpha=0.25,
                                    lw=0, label="forbidden region (sphere)"))
        elif isinstance(r, HalfSpace) and abs(r.normal_out[j]) > 0.99:
            lim = r.point[j] * 1e3
            ax.axhline(lim, color="tab:red", alpha=0.5, lw=1, ls="--",
                       label="forbidden half-space boundary")


def plot_paths(runs: dict, path) -> Path:
    """The probe path (true position) of each mode over the plan, in the x-z and x-y planes;
    targets as black crosses, perforations as dots, forbidden regions in red. One legend for
    the figure, below the panels; a failed run (:meth:`PlanRun.outcome`) is titled FAILED in
    red with its reason."""
    modes = list(runs)
    fig, axes = plt.subplots(len(modes), 2, figsize=(11, 4.2 * len(modes)), squeeze=False,
                             constrained_layout=True)
    for row, mode in enumerate(modes):
        res = runs[mode]
        x = res._x() * 1e3
        tg = res.plan.positions * 1e3
        perf = res.perforation_xyz * 1e3
        color = _COLORS.get(mode, "tab:purple")
        outcome = res.outcome()
        for col, (i, j, xl, yl) in enumerate(_VIEWS):
            ax = axes[row, col]
            ax.plot(x[:, i], x[:, j], color=color, lw=0.8, alpha=0.8,
                    label=f"probe path, {mode}")
            ax.plot(x[:1, i], x[:1, j], "o", mfc="none", mec="k", ms=7, label="start")
            ax.scatter(tg[:, i], tg[:, j], marker="x", color="k", s=40, zorder=3,
                       label="targets")
            if len(perf):
                ax.scatter(perf[:, i], perf[:, j], marker="o", s=18, color=color,
                           edgecolor="k", zorder=4, label="perforations")
            _draw_regions(ax, res.regions, i, j)
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.set_aspect("equal", adjustable="datalim")
            err = res.error_norms * 1e3
            mean = f"{err.mean():.2f} mm" if len(err) else "n/a"
            view = "x-z" if col == 0 else "x-y"
            if outcome["status"] == "failed":
                # the reason under the title, outside the data
                why = "\n".join(textwrap.wrap(str(outcome.get("reason", "")), 70))
                ax.set_title(f"FAILED {res.params.name} / {mode} ({view})\n{why}",
                             color="tab:red", fontsize=9)
            else:
                ax.set_title(f"{res.params.name} / {mode} ({view}): mean targeting error "
                             f"{mean}", fontsize=10)
    seen: dict = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    fig.legend(seen.values(), seen.keys(), loc="outside lower center", ncols=4, fontsize=8,
               frameon=False)
    fig.suptitle(f"Guidance on the {runs[modes[0]].params.name} robot: probe paths (true "
                 "position) over the plan, in mm")
    return _save(fig, path)


def plot_errors(runs: dict, path, reference: dict | None = None) -> Path:
    """Targeting error per target (log scale), one panel per robot, one bar per mode; the
    reference study's freehand and robot-guided means as lines."""
    robots = list(runs)
    fig, axes = plt.subplots(len(robots), 1, figsize=(12, 3.8 * len(robots)), squeeze=False,
                             constrained_layout=True)
    for row, robot in enumerate(robots):
        ax = axes[row, 0]
        by_mode = runs[robot]
        modes = list(by_mode)
        width = 0.8 / max(len(modes), 1)
        names = None
        for k, mode in enumerate(modes):
            res = by_mode[mode]
            names = res.plan.names
            err = np.full(len(res.plan), np.nan)
            err[res.perforation_index] = res.error_norms * 1e3
            pos = np.arange(len(err)) + (k - (len(modes) - 1) / 2) * width
            ax.bar(pos, err, width, color=_COLORS.get(mode, "tab:purple"),
                   label=f"{mode} (mean {np.nanmean(err):.2f} mm)")
        if reference:
            ax.axhline(reference["freehand_mm"], color="k", ls="--", lw=1,
                       label=f"reference freehand {reference['freehand_mm']} mm")
            ax.axhline(reference["robot_guidance_mm"], color="k", ls=":", lw=1,
                       label=f"reference robot guidance {reference['robot_guidance_mm']} mm")
        ax.set_yscale("log")
        ax.set_ylabel("targeting error (mm)")
        ax.set_xticks(np.arange(len(names or [])), names or [], rotation=30, ha="right")
        ax.set_title(f"{robot}: error at each perforation")
        ax.legend(fontsize=8, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)

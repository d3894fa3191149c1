"""Figures of the designer: the Pareto front (force, coverage, size) with the thesis's presets
and the pick, and maps over the cloud of one design."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon_twin.optimize.design.evaluate import PointMaps  # noqa: E402
from falcon_twin.optimize.design.problem import GOAL, DesignTable  # noqa: E402

__all__ = ["plot_front", "plot_maps"]

_MARKERS = ("s", "D", "^", "v", "P", "X")


def plot_front(front: DesignTable, path, *, archive: DesignTable | None = None,
               presets: dict[str, dict] | None = None, pick: int | None = None,
               goal: dict | None = None, title: str = "") -> Path:
    """Three panels: force vs coverage (colour: reach), force vs reach and coverage vs reach
    (colour: the other objective). ``presets``: label -> a row of fields (as the front's)."""
    goal = goal or GOAL
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 4, figsize=(23, 5.8), constrained_layout=True)
    cov = 100 * front["coverage"]
    force = front["force_min_N"]
    reach = front["reach_mm"]
    panels = ((cov, force, reach, "coverage [%]", "force in every direction, worst pose [N]",
               "reach a + b + 2d [mm]"),
              (reach, force, cov, "reach a + b + 2d [mm]",
               "force in every direction, worst pose [N]", "coverage [%]"),
              (reach, cov, force, "reach a + b + 2d [mm]", "coverage [%]", "force [N]"))
    keys = {"coverage [%]": lambda r: 100 * r["coverage"],
            "force in every direction, worst pose [N]": lambda r: r["force_min_N"],
            "reach a + b + 2d [mm]": lambda r: r["reach_mm"]}
    for ax, (u, v, c, xl, yl, cl) in zip(axes[:3], panels, strict=True):
        if archive is not None and len(archive):
            au = {"coverage [%]": 100 * archive["coverage"],
                  "force in every direction, worst pose [N]": archive["force_min_N"],
                  "reach a + b + 2d [mm]": archive["reach_mm"]}
            ax.scatter(au[xl], au[yl], s=2, color="0.85", lw=0, zorder=1,
                       label="all evaluated designs")
        hi = np.nanpercentile(c, 95) if len(c) else None
        sc = ax.scatter(u, v, c=c, s=14, cmap="viridis", zorder=2, label="Pareto front",
                        vmax=hi)
        fig.colorbar(sc, ax=ax, label=cl, shrink=0.85)
        for m, (label, row) in zip(_MARKERS, (presets or {}).items(), strict=False):
            ax.scatter([keys[xl](row)], [keys[yl](row)], marker=m, s=70, color="tab:red",
                       edgecolor="k", zorder=4, label=label)
        if pick is not None:
            r = front.row(pick)
            ax.scatter([keys[xl](r)], [keys[yl](r)], marker="*", s=260, color="gold",
                       edgecolor="k", zorder=5, label=f"pick (front #{pick})")
        if yl.startswith("force"):
            ax.axhline(goal["force_N"], color="tab:red", ls="--", lw=1,
                       label=f"goal {goal['force_N']:g} N")
        if xl.startswith("coverage") or yl.startswith("coverage"):
            line = ax.axvline if xl.startswith("coverage") else ax.axhline
            line(100 * goal["coverage"], color="tab:purple", ls=":", lw=1,
                 label=f"goal {goal['coverage']:.0%} coverage")
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    lows = [float(np.nanmin(force))] if len(force) else []
    lows += [r["force_min_N"] for r in (presets or {}).values() if np.isfinite(r["force_min_N"])]
    for ax in axes[:2]:
        ax.set_ylim(bottom=min([-0.5, *lows]) - 0.3)
    # the goal's corner: designs of the front covering the goal's share, force vs a + b
    ax = axes[3]
    sel = front["coverage"] >= goal["coverage"]
    if sel.any():
        sc = ax.scatter(front["a_plus_b_mm"][sel], front["force_min_N"][sel],
                        c=front["torque_needed_Nm"][sel], s=16, cmap="coolwarm")
        fig.colorbar(sc, ax=ax, shrink=0.85,
                     label=f"joint torque for {goal['force_N']:g} N everywhere [N m]")
    if pick is not None and front["coverage"][pick] >= goal["coverage"]:
        ax.scatter([front["a_plus_b_mm"][pick]], [front["force_min_N"][pick]], marker="*",
                   s=260, color="gold", edgecolor="k", zorder=5)
    ax.axhline(goal["force_N"], color="tab:red", ls="--", lw=1)
    ax.axvline(goal["a_plus_b_mm"], color="tab:red", ls="--", lw=1)
    ax.fill_between([0, goal["a_plus_b_mm"]], goal["force_N"], goal["force_N"] + 50,
                    color="tab:green", alpha=0.08, label="goal region")
    ax.set_xlim(left=min(100.0, float(np.min(front["a_plus_b_mm"][sel]))) if sel.any() else 0)
    top = float(np.nanmax(front["force_min_N"][sel])) if sel.any() else goal["force_N"]
    ax.set_ylim(min(-0.5, *(front["force_min_N"][sel] if sel.any() else [0])) - 0.2,
                max(top, goal["force_N"]) + 1.0)
    ax.set_xlabel("a + b [mm]")
    ax.set_ylabel("force in every direction, worst pose [N]")
    ax.set_title(f"front designs covering >= {goal['coverage']:.0%}: the goal is the green "
                 "corner", fontsize=9)
    ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(dict(zip(labels, handles, strict=False)).values(),
               dict(zip(labels, handles, strict=False)).keys(), loc="outside lower center",
               ncols=4)
    fig.suptitle(title or "Designer's Pareto front (NSGA-II)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_maps(cloud_xyz, maps: PointMaps, path, *, label: str = "", z: float = 0.0,
              counts_per_radian: float = 1.0) -> Path:
    """Force, cond(J), |det A_r| and resolution over the cloud (robot frame, mm), in the xz and
    xy projections; uncovered poses grey."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    p = (np.asarray(cloud_xyz) + np.array([0.0, 0.0, z])) * 1e3
    with np.errstate(divide="ignore", invalid="ignore"):
        fields = (("force in every direction [N]", maps.force, "viridis"),
                  ("cond(J)", 1.0 / maps.inv_cond, "magma_r"),
                  ("|det A_r| (within ranges)", np.abs(maps.det), "cividis"),
                  ("platform step per count [mm]", maps.step / counts_per_radian * 1e3,
                   "plasma"))
    fig, axes = plt.subplots(2, 4, figsize=(20, 8.5), constrained_layout=True)
    good = maps.good
    for col, (name, val, cmap) in enumerate(fields):
        for row, (iu, iv) in enumerate(((0, 2), (0, 1))):
            ax = axes[row, col]
            show = np.isfinite(val) & (good if col != 2 else maps.within)
            ax.scatter(p[~show, iu], p[~show, iv], s=1, color="0.8", lw=0,
                       label="not covered")
            order = np.argsort(val[show]) if col in (0,) else np.argsort(-val[show])
            sc = ax.scatter(p[show, iu][order], p[show, iv][order], c=val[show][order], s=1.5,
                            cmap=cmap, lw=0)
            fig.colorbar(sc, ax=ax, label=name, shrink=0.85)
            ax.set_xlabel("xyz"[iu] + " [mm]")
            ax.set_ylabel("xyz"[iv] + " [mm]")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(name)
    n = len(good)
    fig.suptitle(f"{label}: {int(good.sum())} of {n} poses covered ({good.mean():.2%}); "
                 f"grey: not covered (SYNTHETIC cloud)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

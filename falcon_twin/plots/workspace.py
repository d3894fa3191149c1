"""Figure of usable workspaces side by side (thesis Fig 12b)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon_twin.workspace import THESIS_FIG12_EXTENTS, Workspace  # noqa: E402

COLORS = ("tab:green", "tab:blue", "tab:orange", "tab:red", "tab:purple")


def plot_workspaces(workspaces: Sequence[Workspace], path: str | Path, *,
                    clouds: Sequence | None = None, slab: float = 0.01) -> Path:
    """Cross-sections through each home point (top row) and silhouettes (bottom row) of the
    usable workspaces, overlaid, in millimetres; thesis Fig 12 extents drawn dashed.

    ``clouds``: per workspace, the pose cloud it is to reach, ``(N, 3)`` m in that robot's
    frame (the base-frame cloud shifted by the design's ``z``), or None: drawn as dots in the
    design's colour, all of it in the silhouettes, the points within ``slab`` (m) of each
    cross-section's plane in the top row; the legend counts the poses outside the usable
    workspace."""
    if clouds is not None and len(clouds) != len(workspaces):
        raise ValueError(f"clouds must have one entry per workspace ({len(workspaces)}), "
                         f"got {len(clouds)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(2, 3, figsize=(15, 9.5), constrained_layout=True)
    planes = (("x", "y", 2), ("x", "z", 1), ("y", "z", 0))
    for k, ws in enumerate(workspaces):
        color = COLORS[k % len(COLORS)]
        grid = {"x": ws.x * 1e3, "y": ws.y * 1e3, "z": ws.z * 1e3}
        axes_m = (ws.x, ws.y, ws.z)
        ih = [int(np.argmin(np.abs(v - h))) for v, h in zip(axes_m, ws.home, strict=True)]
        for col, (u, v, normal) in enumerate(planes):
            section = np.take(ws.mask, ih[normal], axis=normal)
            silhouette = ws.mask.any(axis=normal)
            for row, img in enumerate((section, silhouette)):
                ax = axes[row, col]
                ax.contourf(grid[u], grid[v], img.T.astype(float), levels=[0.5, 1.5],
                            colors=[color], alpha=0.35)
                ax.contour(grid[u], grid[v], img.T.astype(float), levels=[0.5], colors=[color],
                           linewidths=1.5)
                ax.plot([], [], color=color, lw=6, alpha=0.5, label=ws.params.name)
                thesis = THESIS_FIG12_EXTENTS.get(ws.params.name)
                if thesis is not None:
                    (u0, u1), (v0, v1) = (np.array(thesis[u]) * 1e3, np.array(thesis[v]) * 1e3)
                    ax.plot([u0, u1, u1, u0, u0], [v0, v0, v1, v1, v0], "--", color=color, lw=1,
                            label=f"{ws.params.name}: thesis Fig 12 extents")
        pts = None if clouds is None or clouds[k] is None else np.asarray(clouds[k]) * 1e3
        if pts is not None:
            inside = _inside(ws, pts / 1e3)
            for col, (u, v, normal) in enumerate(planes):
                iu, iv = "xyz".index(u), "xyz".index(v)
                near = np.abs(pts[:, normal] - ws.home[normal] * 1e3) <= slab * 1e3
                for row, sel in ((0, near), (1, slice(None))):
                    ax = axes[row, col]
                    ax.scatter(pts[sel, iu], pts[sel, iv], s=1.5, color=color, alpha=0.6,
                               lw=0, zorder=3)
            n_out = int(np.count_nonzero(~inside))
            axes[0, 0].scatter([], [], s=12, color=color,
                               label=f"{ws.params.name}: pose cloud ({len(pts)} poses, "
                                     f"{n_out} outside the usable workspace)")
    ext = [ws.extents() for ws in workspaces if ws.mask.any()]
    bounds = {k: (min(e[k][0] for e in ext) * 1e3 - 20, max(e[k][1] for e in ext) * 1e3 + 20)
              for k in "xyz"} if ext else {}
    for col, (u, v, normal) in enumerate(planes):
        n = "xyz"[normal]
        for row in range(2):
            if bounds:
                axes[row, col].set_xlim(*bounds[u])
                axes[row, col].set_ylim(min(bounds[v][0], -20 if v == "z" else bounds[v][0]),
                                        bounds[v][1])
        axes[0, col].set_title(f"{u}{v} cross-section through home ({n} = home {n})")
        axes[1, col].set_title(f"{u}{v} silhouette (projection along {n})")
        for row in range(2):
            ax = axes[row, col]
            ax.set_xlabel(f"{u} [mm]")
            ax.set_ylabel(f"{v} [mm]")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    fig.legend(unique.values(), unique.keys(), loc="outside lower center", ncols=2)
    fig.suptitle("Usable workspace: reachable, within joint limits, in front of the base, "
                 "away from singularities")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _inside(ws: Workspace, xyz: np.ndarray) -> np.ndarray:
    """Whether each point ``(N, 3)`` m falls in a usable cell of ``ws``'s grid (nearest)."""
    idx = []
    for axis, grid in zip(range(3), (ws.x, ws.y, ws.z), strict=True):
        step = grid[1] - grid[0] if len(grid) > 1 else 1.0
        i = np.rint((xyz[:, axis] - grid[0]) / step).astype(int)
        idx.append(i)
    ok = np.ones(len(xyz), bool)
    for i, grid in zip(idx, (ws.x, ws.y, ws.z), strict=True):
        ok &= (i >= 0) & (i < len(grid))
    res = np.zeros(len(xyz), bool)
    res[ok] = ws.mask[idx[0][ok], idx[1][ok], idx[2][ok]]
    return res

"""Figures of a grid search (thesis Figs 10 and 11)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon_twin.optimize.grid import PARAM_NAMES  # noqa: E402
from falcon_twin.optimize.search import SearchResult  # noqa: E402

__all__ = ["best_by_parameter", "plot_by_parameter"]


def best_by_parameter(result: SearchResult, by: str = "a", mode: str | None = None):
    """For each value of parameter ``by``, the flat index of the best set with that value
    (under ``mode``'s rule), or -1 where no set qualifies. Returns ``(values, indices)``."""
    if by not in PARAM_NAMES:
        raise ValueError(f"unknown parameter {by!r}; valid: {', '.join(PARAM_NAMES)}")
    mode = result.mode if mode is None else mode
    axis = PARAM_NAMES.index(by)
    values = getattr(result.grid, by)
    if mode == "faithful":
        score = np.where(result.reached > 0, result.mean_w, -np.inf)
    else:
        ok = (result.good >= result.min_good) & np.isfinite(result.mean_inv_cond)
        score = np.where(ok, result.mean_inv_cond, -np.inf)
    idx = []
    shape = result.grid.shape
    for i in range(len(values)):
        sl = np.take(score, i, axis=axis)
        if not np.any(np.isfinite(sl)):
            idx.append(-1)
            continue
        sub = list(np.unravel_index(int(np.argmax(sl)), sl.shape))
        sub.insert(axis, i)
        idx.append(int(np.ravel_multi_index(sub, shape)))
    return values, np.array(idx)


def plot_by_parameter(result: SearchResult, path: str | Path, *, by: str = "a",
                      mode: str | None = None, title: str | None = None) -> Path:
    """Figs 10/11: top, the best set's parameters (mm) for each value of ``by``; bottom, its
    score (mean manipulability, or mean 1/cond(J) in well-posed mode) and the points it
    reaches."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = result.mode if mode is None else mode
    values, idx = best_by_parameter(result, by, mode)
    ok = idx >= 0
    pts = np.array([list(result.grid.point(k).values()) if k >= 0 else [np.nan] * 6
                    for k in idx]) * 1e3
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 8), sharex=True,
                                      constrained_layout=True)
    for j, name in enumerate(PARAM_NAMES):
        top.plot(values[ok] * 1e3, pts[ok, j], "o-", label=f"{name}")
    top.set_ylabel("parameter of the best set [mm]")
    # above the panel, outside the data (a parameter at the top of its range is not hidden)
    top.legend(ncols=6, fontsize=8, loc="lower center", bbox_to_anchor=(0.5, 1.0),
               frameon=False, title="parameters of the best set", title_fontsize=8)
    top.grid(alpha=0.3)
    flat = {n: None for n in ("reached", "mean_w", "good", "mean_inv_cond")}
    for n in flat:
        arr = getattr(result, n)
        flat[n] = None if arr is None else arr.ravel()
    if mode == "faithful":
        score, label = flat["mean_w"], "mean manipulability w (eq 44) [m^3/rad^3]"
        count, clabel = flat["reached"], ("points reached, in joint ranges"
                                          if result.joint_limits else "points reached")
    else:
        score, label = flat["mean_inv_cond"], "mean 1/cond(J) over good points"
        count, clabel = flat["good"], "good points (reached, working mode, margin)"
    k = idx[ok]
    bottom.plot(values[ok] * 1e3, score[k], "s-", color="tab:red", label=label)
    bottom.set_ylabel(label, color="tab:red")
    bottom.set_xlabel(f"{by} [mm]")
    bottom.grid(alpha=0.3)
    twin = bottom.twinx()
    twin.plot(values[ok] * 1e3, count[k], "^--", color="tab:blue", label=clabel)
    twin.axhline(result.n_points, color="tab:blue", lw=0.8, ls=":")
    twin.set_ylabel(f"{clabel} (of {result.n_points})", color="tab:blue")
    if mode == "faithful" and np.all(score[k] > 0):
        bottom.set_yscale("log")  # near-singular sets make w span decades (ERRATA)
    cloud = (result.cloud_label or "cloud").split(" (")[0]
    ranges = "joint ranges on" if result.joint_limits else "no joint ranges"
    fig.suptitle(title or f"{result.grid.name}, {mode} selection ({ranges}): best set for each "
                 f"{by}\n{cloud}", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

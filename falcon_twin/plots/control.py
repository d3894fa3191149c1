"""Figures of the control experiments: torque validation, Fig 19 tracking, PID step responses.

Headless (Agg). Inputs are the arrays the experiments produce; lengths are drawn in mm.
"""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_torque_validation", "plot_tracking", "plot_tracking_xy", "plot_step_responses",
           "tracking_figure", "tracking_xy_figure"]


def _save(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_torque_validation(cases: dict, path, window: float = 1.5) -> Path:
    """Applied vs analytic (eq 39) joint torques, one row per model, one column per joint,
    over the first ``window`` seconds; the error is drawn in red."""
    fig, axes = plt.subplots(len(cases), 3, figsize=(14, 3.6 * len(cases)), squeeze=False,
                             constrained_layout=True)
    for row, (name, (ex, res)) in enumerate(cases.items()):
        sel = ex.time <= ex.time[0] + window
        t = ex.time[sel]
        for j in range(3):
            ax = axes[row, j]
            ax.plot(t, ex.tau_applied[sel, j] * 1e3, color="k", lw=1.2, label="applied (MuJoCo)")
            ax.plot(t, res["tau_model"][sel, j] * 1e3, color="tab:blue", lw=1, ls="--",
                    label="eq 39 along the trajectory")
            ax.plot(t, (res["tau_model"][sel, j] - ex.tau_applied[sel, j]) * 1e3,
                    color="tab:red", lw=0.8, label="difference (eq 39 - applied)")
            ax.set_title(f"{name}: joint {j + 1} "
                         f"(rel. RMS error {res['rel_rms_error_per_joint'][j] * 100:.2f} %)")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("torque [mN m]")
            ax.grid(alpha=0.3)
    _figure_legend(fig, axes)
    fig.suptitle(f"Joint torques along an excitation: MuJoCo against the analytic model (eq 39), "
                 f"first {window:g} s")
    return _save(fig, path)


def _split(runs: dict, failed: dict | None) -> tuple[dict, dict]:
    failed = failed or {}
    unknown = set(failed) - set(runs)
    if unknown:
        raise ValueError(f"failed names runs that are not in runs: {sorted(unknown)}")
    ok = {k: v for k, v in runs.items() if k not in failed}
    bad = {k: v for k, v in runs.items() if k in failed}
    return ok, bad


def plot_tracking(runs: dict, path, title: str = "", lead_in: float | None = None,
                  failed: dict | None = None) -> Path:
    """:func:`tracking_figure` saved to ``path`` (PNG)."""
    return _save(tracking_figure(runs, title=title, lead_in=lead_in, failed=failed), path)


def tracking_figure(runs: dict, *, title: str = "", lead_in: float | None = None,
                    failed: dict | None = None):
    """Fig 19 style: desired (dashed) and actual X, Y, Z against time, one column per axis,
    one row per run. ``runs`` maps a label to ``(t, x_ref, x)`` arrays (s, m); a dotted line
    marks the end of the ``lead_in`` (s). ``failed`` maps the labels of failed runs to their
    reason: their rows come last, titled FAILED in red with the reason and the stop time, the
    stop marked by a line; every row shares
    the time axis of the longest run, so a run that stopped early shows where it stopped.
    The legend sits below the panels, outside the data."""
    ok, bad = _split(runs, failed)
    order = list(ok) + list(bad)
    t_end = max(float(runs[k][0][-1]) for k in order)
    fig, axes = plt.subplots(len(order), 3, figsize=(15, 2.9 * len(order) + 0.8),
                             squeeze=False, constrained_layout=True, sharex=True)
    for row, label in enumerate(order):
        t, x_ref, x = runs[label]
        is_bad = label in bad
        for k, axis in enumerate("XYZ"):
            ax = axes[row, k]
            ax.plot(t, x_ref[:, k] * 1e3, "k--", lw=1.2, label="desired X*, Y*, Z*")
            ax.plot(t, x[:, k] * 1e3, color="tab:red" if is_bad else "tab:blue", lw=1.2,
                    label="actual" if not is_bad else "actual (FAILED run)")
            if lead_in:
                ax.axvline(lead_in, color="gray", ls=":", lw=1, label="end of the lead-in")
            if is_bad:
                ax.axvline(t[-1], color="tab:red", ls="-", lw=1, alpha=0.6,
                           label="run stopped")
                ax.set_title(f"FAILED {label}: {axis}", color="tab:red", fontsize=10)
            else:
                ax.set_title(f"{label}: {axis}", fontsize=10)
            ax.set_xlim(0, t_end)
            ax.set_ylabel(f"{axis} about the centre [mm]")
            ax.grid(alpha=0.3)
        if is_bad:  # why and when, under the first panel's title: outside the data
            why = _wrap(f"stopped at t = {t[-1]:.2f} s: {_reason(failed, label)}", 60)
            axes[row, 0].set_title(f"{axes[row, 0].get_title()}\n{why}", color="tab:red",
                                   fontsize=9)
    for k in range(3):
        axes[-1, k].set_xlabel("t [s]")
    _figure_legend(fig, axes)
    if title:
        fig.suptitle(title)
    return fig


def _reason(failed: dict | None, label: str) -> str:
    return str((failed or {}).get(label) or "failed")


def _wrap(text: str, width: int) -> str:
    return "\n".join(textwrap.wrap(text, width)) or text


def _figure_legend(fig, axes, ncols: int = 5) -> None:
    """One legend for the figure, below the panels (outside every axes)."""
    seen: dict = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(lab, h)
    if seen:
        fig.legend(seen.values(), seen.keys(), loc="outside lower center", ncols=ncols,
                   fontsize=9, frameon=False)


def plot_tracking_xy(runs: dict, path, *, failed: dict | None = None,
                     lead_in: float | None = None) -> Path:
    """:func:`tracking_xy_figure` saved to ``path`` (PNG)."""
    return _save(tracking_xy_figure(runs, failed=failed, lead_in=lead_in), path)


def tracking_xy_figure(runs: dict, *, failed: dict | None = None,
                       lead_in: float | None = None):
    """The ellipse in the xOy plane (mm): left, the desired path and the actual paths of the
    successful runs, axes scaled to them; middle, their tracking error in the plane
    ``|(x, y) - (x*, y*)|`` against time (after ``lead_in``); right (when ``failed`` names
    runs, label -> reason), the failed runs on their own scale, titled FAILED. Legends below
    the panels."""
    ok, bad = _split(runs, failed)
    ncols = 2 + bool(bad)
    fig, axes = plt.subplots(1, ncols, figsize=(6.2 * ncols, 6.8), constrained_layout=True,
                             squeeze=False)
    axes = axes[0]
    ax, err_ax = axes[0], axes[1]
    ref = None
    for label, (t, x_ref, x) in ok.items():
        sel = t >= (lead_in or 0.0)
        if ref is None or np.count_nonzero(sel) > len(ref):
            ref = x_ref[sel]
        ax.plot(x[sel, 0] * 1e3, x[sel, 1] * 1e3, lw=1.1, label=label)
        e = np.linalg.norm((x[sel, :2] - x_ref[sel, :2]) * 1e3, axis=-1)
        err_ax.plot(t[sel], e, lw=1.0, label=label)
    if ref is None:  # no successful run: the longest failed run's reference
        ref = max(runs.values(), key=lambda r: len(r[1]))[1]
    ref_all = max(runs.values(), key=lambda r: len(r[1]))[1]
    # the reference last, thin, on top: never hidden by the runs around it
    ax.plot(ref[:, 0] * 1e3, ref[:, 1] * 1e3, "k--", lw=0.9, zorder=5, label="desired")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x about the centre [mm]")
    ax.set_ylabel("y about the centre [mm]")
    what = "after the lead-in" if lead_in else "whole run"
    ax.set_title(f"xOy path of the {len(ok)} successful runs ({what})")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=2, fontsize=8,
              frameon=False)
    err_ax.set_yscale("log")
    err_ax.set_xlabel("t [s]")
    err_ax.set_ylabel("tracking error in the xOy plane [mm]")
    err_ax.set_title("distance to the desired point (log scale)")
    err_ax.grid(alpha=0.3, which="both")
    if ok:
        err_ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncols=2, fontsize=8,
                      frameon=False)
    if bad:
        fax = axes[2]
        for label, (t, _, x) in bad.items():
            fax.plot(x[:, 0] * 1e3, x[:, 1] * 1e3, lw=1.1, color="tab:red",
                     label=f"FAILED {label} (stopped at {t[-1]:.2f} s)")
            fax.plot(x[-1, 0] * 1e3, x[-1, 1] * 1e3, "x", color="tab:red", ms=9)
        fax.plot(ref_all[:, 0] * 1e3, ref_all[:, 1] * 1e3, "k--", lw=0.9,
                 label="desired (with the lead-in)")
        fax.set_aspect("equal", adjustable="datalim")
        fax.set_xlabel("x about the centre [mm]")
        fax.set_ylabel("y about the centre [mm]")
        fax.set_title("FAILED runs (own scale; x: where each stopped)", color="tab:red")
        fax.grid(alpha=0.3)
        reasons = "\n".join(_wrap(f"{k}: {_reason(failed, k)}", 60) for k in bad)
        fax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, frameon=False,
                   title=reasons, title_fontsize=7)
    fig.suptitle("Fig 19 ellipse in the xOy plane: desired (dashed) and actual paths")
    return fig


def plot_step_responses(curves: list[dict], path) -> Path:
    """Predicted (linear model) and simulated closed-loop velocity step responses.
    Each curve: ``{"label", "t_pred", "y_pred", "t_sim", "y_sim", "reference"}``."""
    fig, axes = plt.subplots(1, len(curves), figsize=(5.2 * len(curves), 4), squeeze=False,
                             constrained_layout=True)
    for ax, c in zip(axes[0], curves, strict=True):
        ax.plot(c["t_pred"] * 1e3, c["y_pred"], "k--", lw=1.4, label="predicted (python-control)")
        ax.plot(c["t_sim"] * 1e3, c["y_sim"], color="tab:blue", lw=1.1,
                label="simulated (MuJoCo, encoder estimate)")
        if "y_true" in c:
            ax.plot(c["t_sim"] * 1e3, c["y_true"], color="tab:orange", lw=1.0,
                    label="simulated (true velocity)")
        ax.axhline(c["reference"], color="gray", lw=0.8)
        ax.set_title(c["label"])
        ax.set_xlabel("t [ms]")
        ax.set_ylabel("joint velocity [rad/s]")
        ax.grid(alpha=0.3)
    _figure_legend(fig, axes, ncols=4)
    fig.suptitle("Closed-loop joint velocity steps: linear model against MuJoCo")
    return _save(fig, path)

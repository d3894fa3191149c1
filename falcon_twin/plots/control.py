"""Figures of the control experiments: torque validation, Fig 19 tracking, PID step responses.

Headless (Agg). Inputs are the arrays the experiments produce; lengths are drawn in mm.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

__all__ = ["plot_torque_validation", "plot_tracking", "plot_tracking_xy", "plot_step_responses"]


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
                    color="tab:red", lw=0.8, label="difference")
            ax.set_title(f"{name}: joint {j + 1} "
                         f"(rel. RMS error {res['rel_rms_error_per_joint'][j] * 100:.2f} %)")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("torque [mN m]")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_tracking(runs: dict, path, title: str = "", lead_in: float | None = None) -> Path:
    """Fig 19 style: desired (dashed) and actual X, Y, Z against time, one column per axis,
    one row per run. ``runs`` maps a label to ``(t, x_ref, x)`` arrays (s, m); a dotted line
    marks the end of the ``lead_in`` (s)."""
    fig, axes = plt.subplots(len(runs), 3, figsize=(15, 2.9 * len(runs)), squeeze=False,
                             constrained_layout=True)
    for row, (label, (t, x_ref, x)) in enumerate(runs.items()):
        for k, axis in enumerate("XYZ"):
            ax = axes[row, k]
            ax.plot(t, x_ref[:, k] * 1e3, "k--", lw=1.2, label=f"{axis}*")
            ax.plot(t, x[:, k] * 1e3, color="tab:blue", lw=1.2, label=axis)
            if lead_in:
                ax.axvline(lead_in, color="gray", ls=":", lw=1)
            ax.set_title(f"{label}: {axis}")
            ax.set_xlabel("t [s]")
            ax.set_ylabel(f"{axis} about the centre [mm]")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_tracking_xy(runs: dict, path) -> Path:
    """The ellipse in the xOy plane: desired and actual paths of every run (mm)."""
    fig, ax = plt.subplots(figsize=(7, 7), constrained_layout=True)
    first = True
    for label, (_, x_ref, x) in runs.items():
        if first:
            ax.plot(x_ref[:, 0] * 1e3, x_ref[:, 1] * 1e3, "k--", lw=1.5, label="desired")
            first = False
        ax.plot(x[:, 0] * 1e3, x[:, 1] * 1e3, lw=1.1, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x about the centre [mm]")
    ax.set_ylabel("y about the centre [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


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
        ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)

"""Figure of a pose cloud with probe axes and the average frame (thesis Fig 3)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon_twin.data.cloud import PoseCloud  # noqa: E402
from falcon_twin.data.frames import base_frame, to_base_frame  # noqa: E402

__all__ = ["plot_cloud"]


def plot_cloud(cloud: PoseCloud, path: str | Path, *, patient: int | None = None,
               every: int = 8, axis_length: float = 0.02) -> Path:
    """Draw the cloud in its base frame (millimetres): points coloured by time, every
    ``every``-th pose with its probe axes (blue: longitudinal ``z``, green: normal to the
    front face ``y``), and the average frame in red/green/blue at the origin (Fig 3).
    ``patient`` selects one patient; the frame is always that of the whole cloud."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    frame = base_frame(cloud)
    shown = cloud if patient is None else cloud.select(patient)
    xyz, R = to_base_frame(shown, frame)
    mm = xyz * 1e3
    L = axis_length * 1e3
    fig = plt.figure(figsize=(10, 8), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    sc = ax.scatter(*mm.T, c=shown.time, s=2, cmap="viridis", alpha=0.6)
    sel = slice(None, None, every)
    for col, color, label in ((2, "tab:blue", "probe axis (z)"), (1, "tab:green", "front (y)")):
        d = R[sel, :, col] * L
        ax.quiver(*mm[sel].T, *d.T, color=color, linewidth=0.6, alpha=0.7, label=label)
    for col, color in enumerate(("red", "green", "blue")):
        ax.quiver(0, 0, 0, *(np.eye(3)[col] * 3 * L), color=color, linewidth=3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    span = np.ptp(mm, axis=0).max() / 2 + L
    centre = mm.mean(axis=0)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - span, c + span)
    fig.colorbar(sc, ax=ax, shrink=0.6, label="time [s]")
    who = "all patients" if patient is None else f"patient {patient}"
    ax.set_title(f"{cloud.label()}\n{who}, base frame = average frame (eq 4); "
                 "average frame axes x/y/z in red/green/blue", fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

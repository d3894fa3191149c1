"""Figure of a pose cloud with probe axes and the average frame (thesis Fig 3)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon_twin.data.cloud import PoseCloud  # noqa: E402
from falcon_twin.data.frames import base_frame, to_base_frame  # noqa: E402

__all__ = ["plot_cloud"]


COLOR_BY = ("patient", "exam_time")


def plot_cloud(cloud: PoseCloud, path: str | Path, *, patient: int | None = None,
               every: int = 8, axis_length: float = 0.02, color_by: str = "patient") -> Path:
    """Draw the cloud in its base frame (millimetres): points coloured by patient
    (``color_by="patient"``, one colour each, named in the legend) or by the time within each
    patient's exam (``"exam_time"``: seconds from that patient's first pose), every
    ``every``-th pose with its probe axes (blue: longitudinal ``z``, green: normal to the
    front face ``y``), and the average frame in red/green/blue at the origin (Fig 3).
    ``patient`` selects one patient; the frame is always that of the whole cloud."""
    if color_by not in COLOR_BY:
        raise ValueError(f"color_by must be one of {', '.join(COLOR_BY)}, got {color_by!r}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every!r}")
    frame = base_frame(cloud)
    shown = cloud if patient is None else cloud.select(patient)
    xyz, R = to_base_frame(shown, frame)
    mm = xyz * 1e3
    L = axis_length * 1e3
    fig = plt.figure(figsize=(11, 8), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    ids = shown.patients
    if color_by == "exam_time":
        t0 = {int(i): shown.time[shown.patient == i].min() for i in ids}
        exam_t = shown.time - np.array([t0[int(i)] for i in shown.patient])
        sc = ax.scatter(*mm.T, c=exam_t, s=4, cmap="viridis", alpha=0.8)
        fig.colorbar(sc, ax=ax, shrink=0.6, label="time within the patient's exam [s]")
    else:
        cmap = plt.get_cmap("tab20" if len(ids) > 10 else "tab10")
        for k, i in enumerate(ids):
            sel_p = shown.patient == i
            ax.scatter(*mm[sel_p].T, s=4, color=cmap(k % cmap.N), alpha=0.8,
                       label=f"patient {int(i)} ({int(sel_p.sum())})")
    sel = slice(None, None, every)
    for col, color, label in ((2, "tab:blue", "probe axis (z)"), (1, "tab:green", "front (y)")):
        d = R[sel, :, col] * L
        ax.quiver(*mm[sel].T, *d.T, color=color, linewidth=0.4, alpha=0.3, label=label)
    for col, color in enumerate(("red", "green", "blue")):
        ax.quiver(0, 0, 0, *(np.eye(3)[col] * 3 * L), color=color, linewidth=3)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    span = np.ptp(mm, axis=0).max() / 2 + L
    centre = mm.mean(axis=0)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
        setter(c - span, c + span)
    who = "all patients" if patient is None else f"patient {patient}"
    colour = "colour: patient" if color_by == "patient" else "colour: time within each exam"

    fig.suptitle("\n".join(textwrap.wrap(cloud.label(), 90))
                 + f"\n{who}, base frame = average frame (eq 4), its axes x/y/z in "
                 f"red/green/blue; {colour}", fontsize=9, x=0.42)
    # outside the axes, right of the plot: never over the points
    fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper", fontsize=7,
               markerscale=4, ncols=1 if len(ids) <= 24 else 2,
               title=f"poses (probe axes of every {every}th)", title_fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

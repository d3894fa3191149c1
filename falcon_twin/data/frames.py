"""The average frame of a pose cloud and its transform into the robot base frame (thesis 2.1, 4.2).

The robot's base frame is assigned to the average frame of the cloud (section 4.2): origin at
the mean marker position, axes those of the mean orientation of eq 4, so ``z`` is the mean
longitudinal axis of the probe. The robot's main displacement axes are ``x`` and ``y``; with
``align_xy`` the frame is also turned about ``z`` so that ``x`` is the direction of the largest
spread of the cloud in the ``xy`` plane (principal component; see :func:`base_frame`).
The optimisation parameter ``z`` (eq 45) then shifts the cloud along ``+z`` (Fig 9).

:func:`design_cloud` gives the optimisers their input: the cloud in the base frame with the
probe orientations kept beside the positions (:class:`DesignCloud`), for objectives on the
probe axis as well as on the positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from falcon_twin.data.cloud import PoseCloud
from falcon_twin.data.quaternion import from_matrix, mean_quaternion, to_matrix

__all__ = ["Frame", "DesignCloud", "average_frame", "base_frame", "design_cloud",
           "to_base_frame"]


class Frame(NamedTuple):
    """A frame in tracker coordinates: ``origin (3,)`` m and ``rotation (3, 3)`` whose columns
    are the frame's axes. ``quaternion (4,)`` is the same rotation, scalar first."""

    origin: np.ndarray
    rotation: np.ndarray
    quaternion: np.ndarray

    def to_local(self, xyz) -> np.ndarray:
        """Tracker-frame points ``(..., 3)`` expressed in this frame."""
        return (np.asarray(xyz, dtype=float) - self.origin) @ self.rotation

    def rotate_to_local(self, R) -> np.ndarray:
        """Tracker-frame orientations ``(..., 3, 3)`` expressed in this frame."""
        return self.rotation.T @ np.asarray(R, dtype=float)


def average_frame(cloud: PoseCloud) -> Frame:
    """Mean position and mean orientation (eq 4, sign ambiguity handled) of all poses."""
    q = mean_quaternion(cloud.quaternion)  # eq 4
    return Frame(cloud.position.mean(axis=0), to_matrix(q), q)


def base_frame(cloud: PoseCloud, *, align_xy: bool = True) -> Frame:
    """The robot base frame for a cloud (section 4.2): the average frame, optionally turned
    about its ``z`` axis so that ``x`` follows the largest ``xy`` spread of the positions.
    The sign of the new ``x`` is chosen so the cloud's third moment along it is >= 0 and ``y``
    completes a right-handed frame, so the result does not depend on the tracker's placement."""
    avg = average_frame(cloud)
    if not align_xy:
        return avg
    local = avg.to_local(cloud.position)
    xy = local[:, :2] - local[:, :2].mean(axis=0)
    _, vecs = np.linalg.eigh(xy.T @ xy)
    u = vecs[:, -1]
    if np.sum((xy @ u) ** 3) < 0:
        u = -u
    c, s = u
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = avg.rotation @ Rz
    return Frame(avg.origin, R, from_matrix(R))


def to_base_frame(cloud: PoseCloud, frame: Frame | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(N, 3)`` m and probe orientations ``(N, 3, 3)`` of the cloud in the robot
    base frame (default :func:`base_frame`). Add the optimisation's ``z`` to ``[:, 2]``
    of a copy (ERRATA E12)."""
    frame = base_frame(cloud) if frame is None else frame
    return frame.to_local(cloud.position), frame.rotate_to_local(to_matrix(cloud.quaternion))


@dataclass(frozen=True, eq=False)
class DesignCloud:
    """A pose cloud in the robot base frame, as the optimisers take it.

    ``xyz (N, 3)`` m: marker positions; ``rotation (N, 3, 3)``: the probe orientations
    (columns: the probe frame's axes, ``z`` the probe's longitudinal axis, ``y`` its front
    face); ``patient (N,)`` and ``time (N,)`` s per pose; ``frame``: the base frame in tracker
    coordinates; ``label``: one line for reports (says SYNTHETIC for a synthetic cloud).

    It is array-like: ``np.asarray(cloud)`` is ``xyz``, so every function that takes a
    ``cloud_xyz (N, 3)`` takes a DesignCloud and the orientations travel with it.
    """

    xyz: np.ndarray
    rotation: np.ndarray
    patient: np.ndarray
    time: np.ndarray
    frame: Frame
    label: str = ""
    synthetic: bool = False

    def __post_init__(self) -> None:
        n = len(self.xyz)
        shapes = (np.shape(self.xyz), np.shape(self.rotation), np.shape(self.patient),
                  np.shape(self.time))
        if shapes != ((n, 3), (n, 3, 3), (n,), (n,)):
            raise ValueError("DesignCloud needs xyz (N, 3), rotation (N, 3, 3), patient (N,), "
                             f"time (N,); got {shapes}")
        for name in ("xyz", "rotation", "patient", "time"):
            v = np.array(getattr(self, name))
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    def __len__(self) -> int:
        return len(self.xyz)

    def __array__(self, dtype=None, copy=None):
        return np.array(self.xyz, dtype=dtype, copy=True)

    @property
    def probe_axis(self) -> np.ndarray:
        """``(N, 3)`` unit vectors: the probe's longitudinal axis in the base frame."""
        return self.rotation[:, :, 2]


def design_cloud(cloud: PoseCloud, frame: Frame | None = None) -> DesignCloud:
    """The cloud in the robot base frame (default :func:`base_frame`) with its orientations,
    patients and times (:class:`DesignCloud`)."""
    frame = base_frame(cloud) if frame is None else frame
    xyz, R = to_base_frame(cloud, frame)
    return DesignCloud(xyz, R, cloud.patient, cloud.time, frame, cloud.label(), cloud.synthetic)

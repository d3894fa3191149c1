"""The average frame of a pose cloud and its transform into the robot base frame (thesis 2.1, 4.2).

The robot's base frame is assigned to the average frame of the cloud (section 4.2): origin at
the mean marker position, axes those of the mean orientation of eq 4, so ``z`` is the mean
longitudinal axis of the probe. The robot's main displacement axes are ``x`` and ``y``; with
``align_xy`` the frame is also turned about ``z`` so that ``x`` is the direction of the largest
spread of the cloud in the ``xy`` plane (principal component; see :func:`base_frame`).
The optimisation parameter ``z`` (eq 45) then shifts the cloud along ``+z`` (Fig 9).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from falcon_twin.data.cloud import PoseCloud
from falcon_twin.data.quaternion import mean_quaternion, to_matrix

__all__ = ["Frame", "average_frame", "base_frame", "to_base_frame"]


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
    from falcon_twin.data.quaternion import from_matrix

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

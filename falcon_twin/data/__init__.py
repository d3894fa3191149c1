"""Biopsy pose clouds: loading tracker exports, the mean orientation of eq 4, the average frame,
the robot base frame (thesis sections 2 and 4.2), and a SYNTHETIC stand-in cloud.

The thesis's tracked poses are not public; :func:`synthetic_cloud` is a documented model of
them, labelled synthetic wherever it is shown.
"""

from falcon_twin.data.cloud import (
    QUAT_NORM_TOL,
    CloudFormatError,
    PoseCloud,
    load_cloud,
    save_cloud,
)
from falcon_twin.data.frames import Frame, average_frame, base_frame, to_base_frame
from falcon_twin.data.quaternion import QuaternionError, mean_quaternion, to_matrix
from falcon_twin.data.synthetic import SyntheticSpec, synthetic_cloud

__all__ = [
    "CloudFormatError",
    "PoseCloud",
    "QUAT_NORM_TOL",
    "load_cloud",
    "save_cloud",
    "Frame",
    "average_frame",
    "base_frame",
    "to_base_frame",
    "QuaternionError",
    "mean_quaternion",
    "to_matrix",
    "SyntheticSpec",
    "synthetic_cloud",
    "default_cloud_xyz",
]


def default_cloud_xyz():
    """The default SYNTHETIC cloud in the robot base frame, ``(10954, 3)`` metres."""
    xyz, _ = to_base_frame(synthetic_cloud())
    return xyz

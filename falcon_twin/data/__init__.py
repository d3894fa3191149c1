"""Biopsy pose clouds: loading tracker exports, the mean orientation of eq 4, the average frame,
the robot base frame (thesis sections 2 and 4.2), and a SYNTHETIC stand-in cloud.

The thesis's tracked poses are not public; :func:`synthetic_cloud` is a documented model of
them, labelled synthetic wherever it is shown.
"""

from falcon_twin.data.cloud import (
    QUAT_NORM_TOL,
    CloudFormatError,
    CloudTimeWarning,
    PoseCloud,
    load_cloud,
    save_cloud,
    time_order_issues,
)
from falcon_twin.data.frames import (
    DesignCloud,
    Frame,
    average_frame,
    base_frame,
    design_cloud,
    to_base_frame,
)
from falcon_twin.data.quaternion import QuaternionError, mean_quaternion, to_matrix
from falcon_twin.data.synthetic import SyntheticSpec, synthetic_cloud

__all__ = [
    "CloudFormatError",
    "CloudTimeWarning",
    "PoseCloud",
    "QUAT_NORM_TOL",
    "load_cloud",
    "save_cloud",
    "time_order_issues",
    "Frame",
    "DesignCloud",
    "design_cloud",
    "average_frame",
    "base_frame",
    "to_base_frame",
    "QuaternionError",
    "mean_quaternion",
    "to_matrix",
    "SyntheticSpec",
    "synthetic_cloud",
    "default_cloud_xyz",
    "default_design_cloud",
]


def default_cloud_xyz():
    """The default SYNTHETIC cloud in the robot base frame, ``(10954, 3)`` metres."""
    xyz, _ = to_base_frame(synthetic_cloud())
    return xyz


def default_design_cloud():
    """The default SYNTHETIC cloud in the robot base frame with its orientations
    (:class:`DesignCloud`); ``np.asarray`` of it is :func:`default_cloud_xyz`."""
    return design_cloud(synthetic_cloud())

"""The generated MuJoCo model of the Falcon: build it from any FalconParams, check it, write it.

``build(params, mass_model="realistic", probe=False) -> mujoco.MjSpec`` is the entry point;
element names live in :mod:`falcon_twin.model.names`.
"""

from falcon_twin.model import names
from falcon_twin.model.analysis import (
    ModelIndex,
    gravity_torques,
    limited_hinges,
    loop_jacobian,
    loop_misfit,
    mobility,
    motion_basis,
    platform_rotation,
    set_platform_force,
)
from falcon_twin.model.home import AssemblyError, HomePose, home_pose
from falcon_twin.model.mjcf import MASS_MODELS, build, compile_model, leg_geometry
from falcon_twin.model.pose import PoseFrames, poses_from_theta1, qpos_from_angles
from falcon_twin.model.stops import WorkingStops, working_stops

__all__ = [
    "names",
    "limited_hinges",
    "build",
    "compile_model",
    "leg_geometry",
    "MASS_MODELS",
    "AssemblyError",
    "HomePose",
    "home_pose",
    "qpos_from_angles",
    "PoseFrames",
    "poses_from_theta1",
    "WorkingStops",
    "working_stops",
    "ModelIndex",
    "gravity_torques",
    "loop_jacobian",
    "loop_misfit",
    "mobility",
    "motion_basis",
    "platform_rotation",
    "set_platform_force",
]

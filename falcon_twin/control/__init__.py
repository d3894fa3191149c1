"""Controllers of the Falcon: PID, velocity loop, IGM position loop, haptic force control,
the safety layer and reference trajectories. They see only the Backend interface
(:mod:`falcon_twin.backends.base`), so the same objects drive the simulator and the hardware."""

from falcon_twin.control.controller import Controller, OpenLoop, PlatformEstimator, RunData, run
from falcon_twin.control.direction_observer import DirectionObserver
from falcon_twin.control.drive import back_emf_duty, duty_to_torque, torque_limit, torque_to_duty
from falcon_twin.control.haptic import HapticController
from falcon_twin.control.pid import PID
from falcon_twin.control.position_loop import PositionLoop, gravity_duty
from falcon_twin.control.safety import (
    SafetyConfig,
    SafetyEvent,
    SafetyLayer,
    check_fixture,
    default_fixture,
)
from falcon_twin.control.trajectory import (
    Dwell,
    Ellipse,
    MinimumJerk,
    Sequence,
    Trajectory,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.control.velocity_loop import (
    VelocityController,
    VelocityEstimator,
    VelocityLoop,
    angle_to_counts,
    counts_to_angle,
)

__all__ = [
    "PID",
    "VelocityEstimator",
    "VelocityLoop",
    "VelocityController",
    "counts_to_angle",
    "angle_to_counts",
    "PositionLoop",
    "gravity_duty",
    "HapticController",
    "SafetyLayer",
    "SafetyConfig",
    "SafetyEvent",
    "check_fixture",
    "default_fixture",
    "Trajectory",
    "Dwell",
    "Ellipse",
    "MinimumJerk",
    "Sequence",
    "thesis_ellipse",
    "with_lead_in",
    "Controller",
    "OpenLoop",
    "PlatformEstimator",
    "DirectionObserver",
    "RunData",
    "run",
    "torque_to_duty",
    "duty_to_torque",
    "back_emf_duty",
    "torque_limit",
]

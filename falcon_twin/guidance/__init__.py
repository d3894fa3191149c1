"""Co-manipulation guidance: biopsy plans, haptic virtual fixtures that lead the probe to the
planned targets, a simulated operator, and the runner that takes a plan through a mode.

Layers: :mod:`~falcon_twin.guidance.plan` (targets, the 12-core template, validation) and
:mod:`~falcon_twin.guidance.fixtures` (force laws) need no backend;
:mod:`~falcon_twin.guidance.controller` renders the laws through the control package's haptic
pipeline and safety layer using only the Backend interface;
:mod:`~falcon_twin.guidance.operator` is the simulated hand (simulator only);
:mod:`~falcon_twin.guidance.run` runs a plan and measures it.
"""

from falcon_twin.guidance.controller import GuidanceController, force_capacity, friction_torque
from falcon_twin.guidance.fixtures import (
    ForbiddenWalls,
    ForceLaw,
    GuidanceField,
    HoldAtTarget,
    Transparent,
    cap,
)
from falcon_twin.guidance.operator import (
    OperatorConfig,
    Perforation,
    PlatformForce,
    SimulatedOperator,
)
from falcon_twin.guidance.plan import (
    BiopsyPlan,
    PlanError,
    Target,
    TargetProblem,
    check_plan,
    load_plan,
    twelve_core,
    validate_plan,
)
from falcon_twin.guidance.run import (
    MODES,
    FixtureConfig,
    PlanRun,
    default_regions,
    make_controller,
    run_plan,
)

__all__ = [
    "BiopsyPlan",
    "Target",
    "TargetProblem",
    "PlanError",
    "twelve_core",
    "load_plan",
    "check_plan",
    "validate_plan",
    "ForceLaw",
    "Transparent",
    "GuidanceField",
    "ForbiddenWalls",
    "HoldAtTarget",
    "cap",
    "GuidanceController",
    "friction_torque",
    "force_capacity",
    "OperatorConfig",
    "SimulatedOperator",
    "Perforation",
    "PlatformForce",
    "MODES",
    "FixtureConfig",
    "PlanRun",
    "default_regions",
    "make_controller",
    "run_plan",
]

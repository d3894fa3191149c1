"""Element names of the generated MJCF, shared by the model, the backends and the tests.

Legs are numbered 1..3 as in the thesis (``phi_1, phi_2, phi_3``); the two rods of a leg's
parallelogram are ``a`` (the one on the +v side) and ``b``.
"""

from __future__ import annotations

__all__ = [
    "LEGS",
    "RODS",
    "PLATFORM",
    "PLATFORM_JOINT",
    "PROBE",
    "PROBE_JOINTS",
    "HOME_KEY",
    "crank",
    "knee",
    "rod",
    "motor_joint",
    "knee_joint",
    "rod_joint",
    "rod_end_site",
    "platform_site",
    "loop",
    "actuator",
    "MOTOR_JOINTS",
    "ACTUATORS",
    "BASE_PLATE",
    "PLATFORM_GEOM",
    "rod_geom",
]

LEGS = (1, 2, 3)
RODS = ("a", "b")

PLATFORM = "platform"  # body; origin at the platform point p of eqs 5-8
PLATFORM_JOINT = "platform_free"  # free joint of the platform
PROBE = "probe"  # TRUS probe body (probe=True)
PROBE_JOINTS = ("probe_rx", "probe_ry")  # passive spherical joint without roll (thesis 5.1)
HOME_KEY = "home"  # keyframe built from the analytic IGM
BASE_PLATE = "base_plate"  # world geom: the plate the platform and the rods rest on
PLATFORM_GEOM = "platform_disc"  # the platform's disc, in contact with the base plate


def crank(leg: int) -> str:
    """Body of link a (the crank) of leg ``leg``."""
    return f"crank{leg}"


def knee(leg: int) -> str:
    """Knee body of leg ``leg`` (the adapter carrying the arm of length 2d)."""
    return f"knee{leg}"


def rod(leg: int, which: str) -> str:
    """One rod of the parallelogram (link b) of leg ``leg``."""
    return f"rod{leg}{which}"


def motor_joint(leg: int) -> str:
    """Actuated hinge; its qpos is the thesis's theta1 of the leg."""
    return f"theta1_{leg}"


def knee_joint(leg: int) -> str:
    """Knee hinge; its qpos is theta2 - theta1 (the thesis's theta2 is absolute)."""
    return f"knee_{leg}"


def rod_joint(leg: int, which: str) -> str:
    """Hinge of one rod at the knee; its qpos is the thesis's theta3."""
    return f"theta3_{leg}{which}"


def rod_geom(leg: int, which: str) -> str:
    """Capsule of one rod, in contact with the base plate."""
    return f"rod{leg}{which}_geom"


def rod_end_site(leg: int, which: str) -> str:
    return f"rod{leg}{which}_end"


def platform_site(leg: int, which: str) -> str:
    return f"platform_ball{leg}{which}"


def loop(leg: int, which: str) -> str:
    """The connect constraint closing one rod onto the platform."""
    return f"loop{leg}{which}"


def actuator(leg: int) -> str:
    """Motor of leg ``leg``; ctrl is the PWM duty in [-1, 1]."""
    return f"motor{leg}"


MOTOR_JOINTS = tuple(motor_joint(i) for i in LEGS)
ACTUATORS = tuple(actuator(i) for i in LEGS)

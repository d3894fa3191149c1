"""DC motor and cable drive of one Falcon axis (thesis 5.2), quasi-static electrical model.

The H-bridge chops the 30 V supply (thesis 5.2): a PWM duty ``u`` in [-1, 1] applies the mean
armature voltage ``V = u * supply_voltage``. With winding resistance ``R_m``, torque constant
``k_t`` (equal to the back-EMF constant in SI units) and the motor shaft speed
``omega_m = cable_ratio * theta1_dot`` (the capstan turns the motor ``cable_ratio`` times per
joint turn), the current and the motor torque are

    i = clip((V - k_t omega_m) / R_m, -i_max, i_max),    tau_m = k_t i,

and the joint receives ``cable_ratio * tau_m``. The rotor inertia, viscous damping and dry
friction of the motor reach the joint multiplied by ``cable_ratio**2``, ``cable_ratio**2`` and
``cable_ratio`` respectively (ERRATA, dynamics). Inductance is neglected (electrical time
constant far below the 1 ms control period).

The inverse, the duty for a wanted joint torque, is the controllers':
:func:`falcon_twin.control.drive.torque_to_duty` (the one inverse drive model).

The MuJoCo model realises the same law exactly with an affine actuator (see
:func:`actuator_parameters`), so the back-EMF is integrated implicitly.

All functions take arrays of any shape and import numpy only.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from falcon_twin.params import FalconParams

__all__ = [
    "ActuatorParameters",
    "voltage",
    "current",
    "motor_torque",
    "joint_torque",
    "actuator_parameters",
    "joint_armature",
    "joint_damping",
    "joint_frictionloss",
    "no_load_speed",
]


def voltage(params: FalconParams, duty) -> np.ndarray:
    """Mean armature voltage (V) of a PWM duty in [-1, 1] (thesis 5.2: 30 V supply)."""
    return np.clip(np.asarray(duty, dtype=float), -1.0, 1.0) * params.supply_voltage


def current(params: FalconParams, duty, theta1_dot) -> np.ndarray:
    """Armature current (A) at joint speed ``theta1_dot`` (rad/s), limited to ``i_max``."""
    omega_m = params.cable_ratio * np.asarray(theta1_dot, dtype=float)  # capstan, thesis 6.3
    i = (voltage(params, duty) - params.k_t * omega_m) / params.R_m  # V = R i + k_e omega (5.2)
    return np.clip(i, -params.i_max, params.i_max)  # driver current limit (DFRobot 2x2A, 5.3)


def motor_torque(params: FalconParams, duty, theta1_dot) -> np.ndarray:
    """Torque at the motor shaft (N m), ``k_t * i``."""
    return params.k_t * current(params, duty, theta1_dot)  # tau = k_t i


def joint_torque(params: FalconParams, duty, theta1_dot) -> np.ndarray:
    """Torque the motor applies at the actuated joint theta1 (N m), through the cable ratio."""
    return params.cable_ratio * motor_torque(params, duty, theta1_dot)


def no_load_speed(params: FalconParams) -> float:
    """Joint speed (rad/s) at full duty where the back-EMF equals the supply voltage."""
    return params.supply_voltage / (params.k_t * params.cable_ratio)


class ActuatorParameters(NamedTuple):
    """An affine MuJoCo actuator equal to :func:`motor_torque` with ``ctrl = duty``:
    ``force = gain * ctrl + bias_velocity * actuator_velocity``, clamped to ``+-force_limit``,
    applied to the joint through ``gear`` (actuator velocity = motor shaft speed)."""

    gain: float  # N m per unit duty, V_s k_t / R_m
    bias_velocity: float  # N m s/rad at the motor shaft, -k_t^2 / R_m (back-EMF)
    force_limit: float  # N m at the motor shaft, k_t i_max
    gear: float  # cable ratio


def actuator_parameters(params: FalconParams) -> ActuatorParameters:
    """Gain, bias and limit of the MuJoCo actuator that reproduces :func:`motor_torque`."""
    return ActuatorParameters(
        gain=params.supply_voltage * params.k_t / params.R_m,  # k_t V / R (5.2)
        bias_velocity=-params.k_t**2 / params.R_m,  # -k_t k_e omega / R (5.2)
        force_limit=params.k_t * params.i_max,  # k_t i_max
        gear=params.cable_ratio,
    )


def joint_armature(params: FalconParams) -> float:
    """Rotor inertia reflected to the joint, ``I_m n^2`` (kg m^2; ERRATA, dynamics)."""
    return params.I_m * params.cable_ratio**2


def joint_damping(params: FalconParams) -> float:
    """Viscous damping reflected to the joint, ``c_d n^2`` (N m s/rad; ERRATA, dynamics)."""
    return params.c_d * params.cable_ratio**2


def joint_frictionloss(params: FalconParams) -> float:
    """Dry friction reflected to the joint, ``coulomb_friction * n`` (N m)."""
    return params.coulomb_friction * params.cable_ratio

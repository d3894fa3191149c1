"""Joint torque <-> PWM duty: the controller's inverse of the drive model in
:mod:`falcon_twin.motor` (thesis 5.2).

:mod:`falcon_twin.motor` maps a duty to a joint torque,
``tau = n k_t clip((u V - k_t n w) / R_m, +-i_max)``. A controller needs the other way round:
the duty that produces the joint torque ``tau`` at joint speed ``w``,

    u = (R_m tau / (n k_t) + k_t n w) / V,

This is the package's one inverse drive model. Its two clippings, in this order:

1. ``tau`` to ``+-n k_t i_max`` (:func:`torque_limit`): a torque beyond the driver's current
   limit gets the duty of the limit torque, not a larger duty that the driver would cut (the
   motor model's torque is the same either way; the duty, the PWM count and the heat are not);
2. the duty to [-1, 1]: at high back-EMF the limit torque may need more than the supply.

The tests check that ``motor.joint_torque(torque_to_duty(tau, w), w) == tau`` wherever neither
limit is active, and that a torque beyond the limit gives the limit torque's duty.
"""

from __future__ import annotations

import numpy as np

from falcon_twin import motor
from falcon_twin.params import FalconParams

__all__ = ["torque_limit", "torque_to_duty", "duty_to_torque", "back_emf_duty"]


def torque_limit(params: FalconParams) -> float:
    """Largest joint torque the driver's current limit allows, ``n k_t i_max`` (N m)."""
    return params.cable_ratio * params.k_t * params.i_max


def back_emf_duty(params: FalconParams, theta1_dot) -> np.ndarray:
    """Duty whose voltage equals the back-EMF at joint speed ``theta1_dot``: zero current,
    ``k_t n w / V`` (thesis 5.2)."""
    w = np.asarray(theta1_dot, dtype=float)
    return params.k_t * params.cable_ratio * w / params.supply_voltage  # V = k_e omega_m


def torque_to_duty(params: FalconParams, tau, theta1_dot) -> np.ndarray:
    """Duty ``(...)`` in [-1, 1] giving the joint torque ``tau`` (N m) at joint speed
    ``theta1_dot`` (rad/s): ``u = (R_m tau / (n k_t) + k_t n w) / V`` (inverse of thesis 5.2's
    ``V = R i + k_e omega``), with ``tau`` first clipped to the current limit."""
    lim = torque_limit(params)
    tau = np.clip(np.asarray(tau, dtype=float), -lim, lim)
    i = tau / (params.cable_ratio * params.k_t)  # tau = n k_t i
    duty = (params.R_m * i) / params.supply_voltage + back_emf_duty(params, theta1_dot)
    return np.clip(duty, -1.0, 1.0)


def duty_to_torque(params: FalconParams, duty, theta1_dot) -> np.ndarray:
    """Joint torque (N m) of a duty at joint speed ``theta1_dot``: :func:`motor.joint_torque`."""
    return motor.joint_torque(params, duty, theta1_dot)

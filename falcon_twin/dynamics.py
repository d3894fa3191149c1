"""Dynamic model of the Falcon in the actuated joints (thesis section 3.4, corrected by ERRATA).

``tau = M(theta) theta_ddot + C(theta, theta_dot) theta_dot + G(theta)`` (eq 39) with the thesis's
lumped masses: link a uniform (``m_a``), each rod's mass ``m_b`` half at the knee B and half at the
platform, the platform plus payload ``m_c``; the moving platform mass is ``m_p = 3 m_b + m_c``
(eq 37). The motor's rotor inertia ``I_m`` and viscous damping ``c_d`` are motor-side values and
reach the joint multiplied by the squared cable ratio (ERRATA, Dynamics).

Angles in radians, torques in N m at the actuated joints, arrays ``(..., 3)`` / ``(..., 3, 3)``.
Each function takes ``theta1`` and solves forward geometry, or takes the platform position ``xyz``
directly when the caller already knows it (faster, and exact). ``gravity`` is the gravity vector
in the base frame (default ``(0, 0, -9.81)``, the thesis's mounting with the base on the ground).
"""

from __future__ import annotations

import numpy as np

from falcon_twin import kinematics
from falcon_twin.params import FalconParams

__all__ = [
    "GRAVITY",
    "joint_inertia",
    "joint_damping",
    "mass_matrix",
    "coriolis",
    "gravity",
    "inverse_dynamics",
    "forward_dynamics",
    "potential_energy",
    "kinetic_energy",
]

GRAVITY = (0.0, 0.0, -9.81)


def joint_inertia(params: FalconParams) -> float:
    """``I_A = n^2 I_m + a^2 (m_a/3 + m_b)`` (eq 35; ERRATA: rotor inertia through the cable)."""
    return params.cable_ratio**2 * params.I_m + params.a**2 * (params.m_a / 3.0 + params.m_b)


def joint_damping(params: FalconParams) -> float:
    """Viscous damping at the joint, ``n^2 c_d`` (eq 33; ERRATA: reflected through the cable)."""
    return params.cable_ratio**2 * params.c_d


def _xyz(params, theta1, xyz):
    if xyz is not None:
        return np.asarray(xyz, dtype=float)
    return kinematics.forward(params, theta1).xyz


def mass_matrix(params: FalconParams, theta1=None, *, xyz=None) -> np.ndarray:
    """``M = I_A I + m_p J^T J`` (eq 40), ``(..., 3, 3)``, kg m^2."""
    J = kinematics.jacobian(params, theta1, xyz=_xyz(params, theta1, xyz))
    return joint_inertia(params) * np.eye(3) + params.m_p * np.swapaxes(J, -1, -2) @ J  # eq 40


def coriolis(params: FalconParams, theta1=None, theta1_dot=None, *, xyz=None) -> np.ndarray:
    """``C = c_d I + m_p J^T J_dot`` (eq 41 with ERRATA E8), ``(..., 3, 3)``, N m s/rad."""
    p = _xyz(params, theta1, xyz)
    J = kinematics.jacobian(params, xyz=p)
    Jd = kinematics.jacobian_dot(params, theta1_dot=theta1_dot, xyz=p)
    return joint_damping(params) * np.eye(3) + params.m_p * np.swapaxes(J, -1, -2) @ Jd  # eq 41


def _crank_tip_derivative(params: FalconParams, theta1: np.ndarray) -> np.ndarray:
    """d(crank tip position)/d(theta1) in the base frame, ``(..., 3 legs, 3 xyz)``, per unit a.

    In leg frame UVW the crank tip moves on ``(cos th1, 0, sin th1)`` (eqs 5, 7); the base-frame
    direction is ``R(phi)^T`` of its derivative (eq 8)."""
    phi = np.asarray(params.phi)
    du, dw = -np.sin(theta1), np.cos(theta1)
    return np.stack([np.cos(phi) * du, np.sin(phi) * du, dw], axis=-1)


def gravity(params: FalconParams, theta1=None, *, xyz=None, gravity=GRAVITY) -> np.ndarray:
    """Gravity torques ``G`` ``(..., 3)``, N m (eq 42 with ERRATA: ``g`` is ``-gravity``).

    For the default gravity ``(0, 0, -g)``:
    ``G = a g (m_a/2 + m_b) cos th1_i + m_p g J^T e_z``.
    """
    return _gravity_torques(params, _xyz(params, theta1, xyz), gravity)


def _gravity_torques(params: FalconParams, p: np.ndarray, gravity) -> np.ndarray:
    ik = kinematics.inverse(params, p)
    gvec = np.asarray(gravity, dtype=float)
    J = kinematics.jacobian(params, xyz=p)
    crank = params.a * (0.5 * params.m_a + params.m_b)  # eq 42, first term
    g_crank = -crank * np.einsum("...ij,j->...i", _crank_tip_derivative(params, ik.theta1), gvec)
    g_plat = -params.m_p * np.einsum("...ji,j->...i", J, gvec)  # eq 42, J^T m_p g
    return g_crank + g_plat


def inverse_dynamics(
    params: FalconParams, theta1, theta1_dot, theta1_ddot, *, xyz=None, gravity=GRAVITY
) -> np.ndarray:
    """Joint torques ``tau = M th_ddot + C th_dot + G`` (eq 39), ``(..., 3)``, N m."""
    p = _xyz(params, theta1, xyz)
    M = mass_matrix(params, xyz=p)
    C = coriolis(params, theta1_dot=theta1_dot, xyz=p)
    G = _gravity_torques(params, p, gravity)
    th_d = np.asarray(theta1_dot, dtype=float)
    th_dd = np.asarray(theta1_ddot, dtype=float)
    return (
        np.einsum("...ij,...j->...i", M, th_dd) + np.einsum("...ij,...j->...i", C, th_d) + G
    )  # eq 39


def forward_dynamics(
    params: FalconParams, theta1, theta1_dot, tau, *, xyz=None, gravity=GRAVITY
) -> np.ndarray:
    """Joint accelerations ``th_ddot = M^-1 (tau - C th_dot - G)`` (eq 39 solved), ``(..., 3)``."""
    p = _xyz(params, theta1, xyz)
    M = mass_matrix(params, xyz=p)
    C = coriolis(params, theta1_dot=theta1_dot, xyz=p)
    G = _gravity_torques(params, p, gravity)
    rhs = np.asarray(tau, dtype=float) - np.einsum("...ij,...j->...i", C, theta1_dot) - G
    return np.linalg.solve(M, rhs[..., None])[..., 0]


def potential_energy(params: FalconParams, theta1=None, *, xyz=None, gravity=GRAVITY):
    """Potential energy of the lumped model ``(...)``, J; its gradient in theta1 is ``G``."""
    p = _xyz(params, theta1, xyz)
    ik = kinematics.inverse(params, p)
    gvec = np.asarray(gravity, dtype=float)
    phi = np.asarray(params.phi)
    th1 = ik.theta1
    tip = np.stack([np.cos(phi) * np.cos(th1), np.sin(phi) * np.cos(th1), np.sin(th1)], axis=-1)
    crank = params.a * (0.5 * params.m_a + params.m_b)
    return -crank * np.einsum("...ij,j->...", tip, gvec) - params.m_p * p @ gvec


def kinetic_energy(params: FalconParams, theta1=None, theta1_dot=None, *, xyz=None):
    """Kinetic energy ``0.5 th_dot^T M th_dot`` ``(...)``, J."""
    M = mass_matrix(params, theta1, xyz=xyz)
    th_d = np.asarray(theta1_dot, dtype=float)
    return 0.5 * np.einsum("...i,...ij,...j->...", th_d, M, th_d)

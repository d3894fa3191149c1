import numpy as np
import pytest
from conftest import random_usable_points
from scipy.integrate import solve_ivp

from falcon_twin import dynamics, kinematics, workspace


def _states(params, n, seed):
    pts = random_usable_points(params, n, seed=seed)
    th = kinematics.inverse(params, pts).theta1
    th_dot = np.random.default_rng(seed).normal(scale=2.0, size=(n, 3))
    return pts, th, th_dot


def test_mass_matrix_symmetric_positive_definite(preset):
    pts, th, _ = _states(preset, 300, 10)
    M = dynamics.mass_matrix(preset, th)
    np.testing.assert_allclose(M, dynamics.mass_matrix(preset, xyz=pts), rtol=1e-9)
    assert np.abs(M - np.swapaxes(M, -1, -2)).max() < 1e-15
    assert (np.linalg.eigvalsh(M) > 0).all()
    # eq 40: the diagonal carries the reflected rotor inertia and link a
    assert (np.diagonal(M, axis1=-2, axis2=-1) >= dynamics.joint_inertia(preset)).all()


def test_Mdot_minus_2C_is_skew_symmetric(preset):
    pts, th, th_dot = _states(preset, 50, 11)
    h = 1e-6
    M_dot = (
        dynamics.mass_matrix(preset, th + h * th_dot)
        - dynamics.mass_matrix(preset, th - h * th_dot)
    ) / (2 * h)
    C = dynamics.coriolis(preset, theta1_dot=th_dot, xyz=pts)
    N = M_dot - 2 * (C - dynamics.joint_damping(preset) * np.eye(3))
    scale = np.abs(M_dot).max(axis=(-2, -1), keepdims=True)
    assert (np.abs(N + np.swapaxes(N, -1, -2)) / scale).max() < 1e-6
    # and the skew test can fail: with C doubled it is far from skew
    N_wrong = M_dot - 4 * (C - dynamics.joint_damping(preset) * np.eye(3))
    assert (np.abs(N_wrong + np.swapaxes(N_wrong, -1, -2)) / scale).max() > 0.1


def test_gravity_is_the_gradient_of_the_potential(preset):
    pts, th, _ = _states(preset, 20, 12)
    G = dynamics.gravity(preset, xyz=pts)
    h = 1e-6
    G_fd = np.stack(
        [
            (
                dynamics.potential_energy(preset, th + h * e)
                - dynamics.potential_energy(preset, th - h * e)
            )
            / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )
    np.testing.assert_allclose(G, G_fd, rtol=1e-6, atol=1e-9)
    # eq 42 in its printed form for the default gravity (0, 0, -g)
    J = kinematics.jacobian(preset, xyz=pts)
    g = 9.81
    G42 = preset.a * g * (preset.m_a / 2 + preset.m_b) * np.cos(th) + preset.m_p * g * J[:, 2, :]
    np.testing.assert_allclose(G, G42, rtol=1e-12, atol=1e-15)
    # another mounting: gravity along +x
    Gx = dynamics.gravity(preset, xyz=pts, gravity=(9.81, 0.0, 0.0))
    assert not np.allclose(Gx, G)


def test_inverse_dynamics_undoes_forward_dynamics(preset):
    pts, th, th_dot = _states(preset, 200, 13)
    tau = np.random.default_rng(1).normal(scale=0.2, size=(200, 3))
    acc = dynamics.forward_dynamics(preset, th, th_dot, tau, xyz=pts)
    back = dynamics.inverse_dynamics(preset, th, th_dot, acc, xyz=pts)
    np.testing.assert_allclose(back, tau, rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_energy_is_conserved_without_damping(preset):
    """1 s of free motion, c_d = 0. Under full gravity the unactuated robot falls out of its
    workspace within 0.2 s, so gravity is weakened to keep the motion inside while G still
    does work."""
    params = preset.replace(c_d=0.0)
    grav = (0.0, 0.0, -0.05)
    home = workspace.home_position(params)
    th0 = kinematics.inverse(params, home).theta1
    th_dot0 = np.array([0.3, -0.2, 0.15])
    last = {"xyz": home}

    def rhs(_t, y):
        th, th_dot = y[:3], y[3:]
        xyz = kinematics.forward_point(params, th, guess=last["xyz"])
        last["xyz"] = xyz
        acc = dynamics.forward_dynamics(params, th, th_dot, np.zeros(3), xyz=xyz, gravity=grav)
        return np.concatenate([th_dot, acc])

    def energy(y):
        return float(
            dynamics.kinetic_energy(params, y[:3], y[3:])
            + dynamics.potential_energy(params, y[:3], gravity=grav)
        )

    sol = solve_ivp(
        rhs,
        (0.0, 1.0),
        np.concatenate([th0, th_dot0]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-13,
        dense_output=False,
    )
    assert sol.success
    e = np.array([energy(y) for y in sol.y.T[:: max(1, sol.y.shape[1] // 20)]])
    e_end = energy(sol.y[:, -1])
    kinetic0 = float(dynamics.kinetic_energy(params, th0, th_dot0))
    assert np.ptp(np.append(e, e_end)) / kinetic0 < 1e-8
    # the motion is real: the robot moved and exchanged kinetic and potential energy
    assert np.linalg.norm(sol.y[:3, -1] - th0) > 0.05
    dV = float(dynamics.potential_energy(params, sol.y[:3, -1], gravity=grav)) - float(
        dynamics.potential_energy(params, th0, gravity=grav)
    )
    assert abs(dV) > 1e-3 * kinetic0  # gravity did work: the test exercises G

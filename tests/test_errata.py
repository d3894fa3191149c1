"""The thesis's printed forms that docs/errata.md corrects: each test shows the printed form
failing where the correction the code uses holds (entries E1-E3, E6-E8 and the ill-posed cost;
the other entries are checked in the tests the errata page names)."""

import numpy as np
import pytest
from conftest import random_usable_points

from falcon_twin import FalconParams, kinematics, workspace


def _legs(params, n, seed):
    pts = random_usable_points(params, n, seed=seed)
    ik = kinematics.inverse(params, pts)
    q = kinematics.leg_frame_points(params, pts)
    return pts, ik, q[..., 0], q[..., 1], q[..., 2]


def _theta1_eq12(params, ik, pu, pw, l2, sign=-1.0):
    """theta1 from the half-angle quadratic of eqs 10-12 with the given ``l2``."""
    a, c, d, b = params.a, params.c, params.d, params.b
    K = 2 * d + b * np.sin(ik.theta3)
    l0 = pw**2 + pu**2 + 2 * c * pu - K**2 - 2 * a * pu + (a - c) ** 2  # eq 11
    l1 = -4 * a * pw  # eq 11
    with np.errstate(invalid="ignore"):
        t = (-l1 + sign * np.sqrt(l1**2 - 4 * l2 * l0)) / (2 * l2)  # eq 12
    return 2 * np.arctan(t), K


def test_e1_printed_l2_fails_and_the_corrected_one_gives_the_igm(preset):
    _, ik, pu, pv, pw = _legs(preset, 1000, seed=21)
    a, c = preset.a, preset.c
    K = 2 * preset.d + preset.b * np.sin(ik.theta3)
    l2_printed = pw**2 + pv**2 + 2 * c * pv - K**2 + 2 * a * pv + (a + c) ** 2  # eq 11 printed
    l2_fixed = pw**2 + pu**2 + 2 * c * pu - K**2 + 2 * a * pu + (a + c) ** 2  # E1
    th_fixed, _ = _theta1_eq12(preset, ik, pu, pw, l2_fixed)
    th_printed, _ = _theta1_eq12(preset, ik, pu, pw, l2_printed)
    assert np.abs(kinematics.wrap_angle(th_fixed - ik.theta1)).max() < 1e-9
    wrong = ~(np.abs(kinematics.wrap_angle(th_printed - ik.theta1)) < 1e-6)  # NaN: wrong
    assert wrong.mean() > 0.99  # measured 99.7-99.8 % of leg solutions, 23-39 % of them NaN


def test_e2_plain_arctan_gets_the_knee_angle_wrong_where_cos_theta2_is_negative(preset):
    _, ik, pu, _, pw = _legs(preset, 1000, seed=22)
    a, c = preset.a, preset.c
    th2_printed = np.arctan((pw - a * np.sin(ik.theta1)) / (pu - a * np.cos(ik.theta1) + c))
    wrong = np.abs(kinematics.wrap_angle(th2_printed - ik.theta2)) > 1e-6
    np.testing.assert_array_equal(wrong, np.cos(ik.theta2) < 0)
    assert wrong.mean() > 0.95  # measured 98-100 % of leg solutions


def test_e3_both_roots_close_the_leg_but_only_the_minus_root_is_knee_outward(preset):
    _, ik, pu, _, pw = _legs(preset, 1000, seed=23)
    a, c = preset.a, preset.c
    K = 2 * preset.d + preset.b * np.sin(ik.theta3)
    l2 = pw**2 + pu**2 + 2 * c * pu - K**2 + 2 * a * pu + (a + c) ** 2  # E1
    th_plus, _ = _theta1_eq12(preset, ik, pu, pw, l2, sign=+1.0)
    th2_plus = np.arctan2(pw - a * np.sin(th_plus), pu + c - a * np.cos(th_plus))  # E2
    # the '+' root satisfies eqs 5 and 7 as exactly as the '-' root ...
    assert np.abs(a * np.cos(th_plus) - c + np.cos(th2_plus) * K - pu).max() < 1e-12  # eq 5
    assert np.abs(a * np.sin(th_plus) + np.sin(th2_plus) * K - pw).max() < 1e-12  # eq 7
    # ... but it is the knee-inward assembly (B_i < 0), the '-' root the knee-outward one
    B_plus = a * np.sin(th2_plus - th_plus) * np.sin(ik.theta3)  # eq 27
    _, B = kinematics.constraint_matrices(preset, ik)
    assert (B_plus < 0).all() and (B > 0).all()


def test_e3_plus_root_at_the_libnifalcon_reference_point_is_near_190_deg():
    nov = FalconParams.preset("novint")
    xyz = np.array([[0.0, 0.0, 0.11]])
    ik = kinematics.inverse(nov, xyz)
    q = kinematics.leg_frame_points(nov, xyz)
    K = 2 * nov.d + nov.b * np.sin(ik.theta3)
    pu, pw = q[..., 0], q[..., 2]
    l2 = pw**2 + pu**2 + 2 * nov.c * pu - K**2 + 2 * nov.a * pu + (nov.a + nov.c) ** 2  # E1
    th_plus, _ = _theta1_eq12(nov, ik, pu, pw, l2, sign=+1.0)
    deg = np.degrees(np.mod(th_plus, 2 * np.pi))
    assert np.all(np.abs(deg - 190.0) < 10.0)
    assert np.all(np.abs(np.degrees(ik.theta1) - 16.0) < 1.0)


def test_e4_printed_sign_of_s_loses_a_quarter_of_a_central_cube():
    """A 4-inch cube on the axis at z = 110 mm, original robot: 94.8 % of it reached by the
    inverse model with s = +25 mm, 67.6 % with the printed -25 mm."""
    orig = FalconParams.preset("original")
    g = np.linspace(-0.0508, 0.0508, 15)
    cube = np.stack(np.meshgrid(g, g, g + 0.11, indexing="ij"), -1).reshape(-1, 3)
    right = kinematics.inverse(orig, cube).reachable.mean()
    printed = kinematics.inverse(orig.replace(s=-orig.s), cube).reachable.mean()
    assert right == pytest.approx(0.948, abs=5e-4)  # docs/errata.md, a 15^3 grid
    assert printed == pytest.approx(0.676, abs=5e-4)


def _trajectory(params, h=1e-5):
    th0 = kinematics.inverse(params, workspace.home_position(params)).theta1
    w = np.array([1.3, 2.1, 0.7])
    amp = np.radians([8.0, 6.0, 7.0])
    t = np.linspace(0.0, 2.0, 21)[:, None]

    def theta(tt):
        return th0 + amp * np.sin(w * tt)

    th_dot = amp * w * np.cos(w * t)
    th_ddot = -amp * w**2 * np.sin(w * t)
    return t, theta, th_dot, th_ddot, h


def test_e6_e7_acceleration_needs_the_jacobian_rate_term(preset):
    """p_ddot = J th_ddot + J_dot th_dot (E6, E7), against a central difference of forward
    geometry; eq 30's p_ddot = J th_ddot alone misses the J_dot term."""
    t, theta, th_dot, th_ddot, h = _trajectory(preset, h=1e-4)
    xyz = [kinematics.forward(preset, theta(t + k * h)).xyz for k in (-1, 0, 1)]
    p_ddot_fd = (xyz[2] - 2 * xyz[1] + xyz[0]) / h**2
    J = kinematics.jacobian(preset, theta(t))
    Jd = kinematics.jacobian_dot(preset, theta(t), th_dot)
    full = np.einsum("nij,nj->ni", J, th_ddot) + np.einsum("nij,nj->ni", Jd, th_dot)
    eq30 = np.einsum("nij,nj->ni", J, th_ddot)
    scale = np.abs(p_ddot_fd).max()
    assert np.abs(full - p_ddot_fd).max() < 1e-4 * scale
    assert np.abs(eq30 - p_ddot_fd).max() > 1e-2 * scale


def test_e8_printed_eq32_puts_B_on_the_wrong_side(preset):
    """eq 32 as printed, B (d/dt A_r^-1) + B_dot A_r^-1, against d/dt(A_r^-1 B) by central
    differences; the corrected A_r^-1 (B_dot - A_r_dot J) matches it."""
    t, theta, th_dot, _, h = _trajectory(preset)

    def AB(tt):
        return kinematics.constraint_matrices(preset, kinematics.inverse(
            preset, kinematics.forward(preset, theta(tt)).xyz))

    (A_m, B_m), (A, B), (A_p, B_p) = AB(t - h), AB(t), AB(t + h)
    A_dot, B_dot = (A_p - A_m) / (2 * h), (B_p - B_m) / (2 * h)
    Ainv = np.linalg.inv(A)
    Ainv_dot = -Ainv @ A_dot @ Ainv
    J_dot_fd = (np.linalg.solve(A_p, np.eye(3) * B_p[:, None, :])
                - np.linalg.solve(A_m, np.eye(3) * B_m[:, None, :])) / (2 * h)
    diag_B, diag_B_dot = np.eye(3) * B[:, None, :], np.eye(3) * B_dot[:, None, :]
    printed = diag_B @ Ainv_dot + diag_B_dot @ Ainv  # eq 32 as printed
    fixed = kinematics.jacobian_dot(preset, theta(t), th_dot)
    norm = np.linalg.norm(J_dot_fd, axis=(-2, -1))
    assert (np.linalg.norm(fixed - J_dot_fd, axis=(-2, -1)) / norm).max() < 1e-5
    off = np.linalg.norm(printed - J_dot_fd, axis=(-2, -1)) / norm
    assert off.min() > 0.01 and off.max() > 0.1  # measured 1.7-6 % and 13-28 % per preset


@pytest.mark.parametrize("k", [0.5, 2.0])
def test_eq44_scales_with_the_cube_of_the_robot_size(k):
    """The ill-posed cost: w = |det J| grows as k^3 when every length grows by k, so the
    faithful search favours large robots whatever their conditioning (1/cond(J) does not)."""
    p = FalconParams.preset("original")
    big = p.replace(a=k * p.a, b=k * p.b, c=k * p.c, d=k * p.d, r=k * p.r, pv0=k * p.pv0,
                    s=k * p.s)
    pts = random_usable_points(p, 50, seed=24)
    J, Jk = kinematics.jacobian(p, xyz=pts), kinematics.jacobian(big, xyz=k * pts)
    np.testing.assert_allclose(kinematics.manipulability(Jk),
                               k**3 * kinematics.manipulability(J), rtol=1e-9)
    np.testing.assert_allclose(kinematics.condition_number(Jk),
                               kinematics.condition_number(J), rtol=1e-9)

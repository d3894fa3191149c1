import math

import numpy as np
import pytest
from conftest import random_usable_points

from falcon_twin import FalconParams, kinematics, workspace
from falcon_twin.kinematics import NotConvergedError, UnreachableError


def test_inverse_then_forward_round_trip_10k_points(preset):
    pts = random_usable_points(preset, 10_000, seed=1)
    ik = kinematics.inverse(preset, pts)
    assert ik.within_limits.all()
    fk = kinematics.forward(preset, ik.theta1)
    assert fk.converged.all()
    err = np.linalg.norm(fk.xyz - pts, axis=-1)
    assert err.max() < 1e-9


def test_inverse_satisfies_the_leg_equations(preset):
    """The IGM output put back into eqs 5-7 gives the leg-frame point of eq 8."""
    pts = random_usable_points(preset, 500, seed=2)
    ik = kinematics.inverse(preset, pts)
    p = kinematics.leg_frame_points(preset, pts)
    a, b, c, d, s = preset.a, preset.b, preset.c, preset.d, preset.s
    K = 2 * d + b * np.sin(ik.theta3)
    pu = a * np.cos(ik.theta1) - c + np.cos(ik.theta2) * K  # eq 5
    pv = b * np.cos(ik.theta3) + s  # eq 6
    pw = a * np.sin(ik.theta1) + np.sin(ik.theta2) * K  # eq 7
    assert np.abs(np.stack([pu, pv, pw], -1) - p).max() < 1e-12
    # knee-outward root (ERRATA E3): B_i > 0
    _, B = kinematics.constraint_matrices(preset, ik)
    assert (B > 0).all()


def test_forward_holds_the_assembly_mode_and_reports_failures(preset):
    home = workspace.home_position(preset)
    th = kinematics.inverse(preset, home).theta1
    # far outside the actuated range: no assembled configuration in this mode
    bad = th + np.array([0.0, 0.0, 3.0])
    res = kinematics.forward(preset, np.stack([th, bad, np.full(3, np.nan)]))
    assert res.converged.tolist() == [True, False, False]
    assert np.isnan(res.xyz[1:]).all()
    assert np.allclose(res.xyz[0], home, atol=1e-10)
    with pytest.raises(NotConvergedError, match="did not converge"):
        kinematics.forward_point(preset, bad)
    with pytest.raises(ValueError, match="finite"):
        kinematics.forward_point(preset, [np.nan, 0, 0])


def _fd_jacobian(params, th, guess, h=1e-6):
    cols = []
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        plus = kinematics.forward(params, th + e, guess).xyz
        minus = kinematics.forward(params, th - e, guess).xyz
        cols.append((plus - minus) / (2 * h))
    return np.stack(cols, axis=-1)


def test_jacobian_matches_finite_differences_of_forward(preset):
    pts = random_usable_points(preset, 300, seed=3)
    th = kinematics.inverse(preset, pts).theta1
    J = kinematics.jacobian(preset, th)
    J_xyz = kinematics.jacobian(preset, xyz=pts)
    assert np.abs(J - J_xyz).max() < 1e-9 * np.abs(J).max()
    J_fd = _fd_jacobian(preset, th, pts)
    rel = np.linalg.norm(J - J_fd, axis=(-2, -1)) / np.linalg.norm(J, axis=(-2, -1))
    assert rel.max() < 1e-6


def test_jacobian_dot_matches_finite_differences_along_a_trajectory(preset):
    home = workspace.home_position(preset)
    th0 = kinematics.inverse(preset, home).theta1
    t = np.linspace(0.0, 2.0, 41)
    w = np.array([1.3, 2.1, 0.7])
    amp = np.radians([8.0, 6.0, 7.0])
    theta = th0 + amp * np.sin(w * t[:, None])
    theta_dot = amp * w * np.cos(w * t[:, None])
    Jd = kinematics.jacobian_dot(preset, theta, theta_dot)
    h = 1e-6
    th_p = th0 + amp * np.sin(w * (t[:, None] + h))
    th_m = th0 + amp * np.sin(w * (t[:, None] - h))
    Jd_fd = (kinematics.jacobian(preset, th_p) - kinematics.jacobian(preset, th_m)) / (2 * h)
    rel = np.linalg.norm(Jd - Jd_fd, axis=(-2, -1)) / np.linalg.norm(Jd, axis=(-2, -1))
    assert rel.max() < 1e-6


def test_velocity_relation_of_eq_20(preset):
    """A_r p_dot = B th1_dot for J = A_r^-1 B (eqs 20-21, ERRATA E5)."""
    pts = random_usable_points(preset, 100, seed=4)
    ik = kinematics.inverse(preset, pts)
    A, B = kinematics.constraint_matrices(preset, ik)
    J = kinematics.jacobian(preset, xyz=pts)
    th_dot = np.random.default_rng(0).normal(size=(100, 3))
    p_dot = np.einsum("nij,nj->ni", J, th_dot)
    assert np.allclose(np.einsum("nij,nj->ni", A, p_dot), B * th_dot, atol=1e-12)


def test_manipulability_condition_and_det(preset):
    pts = random_usable_points(preset, 200, seed=5)
    J = kinematics.jacobian(preset, xyz=pts)
    w = kinematics.manipulability(J)
    assert np.allclose(w, np.abs(np.linalg.det(J)), rtol=1e-10)  # square J: w = |det J|
    ik = kinematics.inverse(preset, pts)
    A, B = kinematics.constraint_matrices(preset, ik)
    assert np.allclose(w, np.prod(np.abs(B), -1) / np.abs(kinematics.det_Ar(preset, pts)))
    cond = kinematics.condition_number(J)
    assert (cond >= 1).all() and np.isfinite(cond).all()
    assert np.isinf(kinematics.condition_number(np.diag([1.0, 1.0, 0.0])))


def test_unreachable_nan_and_flags(preset):
    far = np.array([0.0, 0.0, 5.0])
    behind = -workspace.home_position(preset)
    pts = np.stack([workspace.home_position(preset), far, [np.nan, 0.0, 0.1], behind])
    ik = kinematics.inverse(preset, pts)
    assert ik.reachable.tolist()[:3] == [True, False, False]
    assert ik.within_limits.tolist() == [True, False, False, False]
    assert np.isnan(ik.theta1[1:3]).all() and np.isfinite(ik.theta1[0]).all()
    with pytest.raises(UnreachableError, match="leg 1"):
        kinematics.inverse_point(preset, far)
    with pytest.raises(UnreachableError, match="joint limit"):
        kinematics.inverse_point(preset, behind)
    with pytest.raises(ValueError, match="finite"):
        kinematics.inverse_point(preset, [np.nan, 0, 0])
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        kinematics.inverse(preset, np.zeros((4, 2)))


def test_scalar_and_batch_give_identical_numbers(preset):
    pts = random_usable_points(preset, 7, seed=6)
    batch = kinematics.inverse(preset, pts.reshape(7, 1, 3))
    J_batch = kinematics.jacobian(preset, xyz=pts)
    for k, p in enumerate(pts):
        one = kinematics.inverse(preset, p)
        np.testing.assert_array_equal(one.theta1, batch.theta1[k, 0])
        np.testing.assert_array_equal(one.theta2, batch.theta2[k, 0])
        np.testing.assert_array_equal(kinematics.jacobian(preset, xyz=p), J_batch[k])
    fk_batch = kinematics.forward(preset, batch.theta1[:, 0])
    for k in range(7):
        np.testing.assert_array_equal(
            kinematics.forward(preset, batch.theta1[k, 0]).xyz, fk_batch.xyz[k]
        )


def test_novint_mid_stroke_parallelogram_is_near_right_angle():
    nov = FalconParams.preset("novint")
    th3 = kinematics.inverse(nov, workspace.home_position(nov)).theta3
    assert np.all(np.abs(np.degrees(th3) - 90.0) < 3.0)
    # ERRATA E4: with the printed s = -25 mm it is far from it
    wrong = kinematics.inverse(nov.replace(s=-0.025), [0.0, 0.0, 0.11]).theta3
    assert np.all(np.abs(np.degrees(wrong) - 90.0) > 20.0)


def test_libnifalcon_reference_angle():
    """ERRATA E3: with the libnifalcon constants at (0, 0, 110 mm) theta1 is about 16 deg."""
    th1 = kinematics.inverse(FalconParams.preset("novint"), [0.0, 0.0, 0.11]).theta1
    assert np.all(np.abs(np.degrees(th1) - 16.0) < 1.0)
    assert math.isclose(float(np.ptp(th1)), 0.0, abs_tol=1e-12)


def test_wrap_angle_range_period_and_scalar_form():
    """The one angle wrap: [-pi, pi), 2 pi periodic, identity inside; the scalar form agrees."""
    rng = np.random.default_rng(11)
    a = np.concatenate([rng.uniform(-40.0, 40.0, 2000), [-np.pi, np.pi, 0.0, 3.0, -3.0]])
    w = kinematics.wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    inside = np.abs(a) < 3.0
    np.testing.assert_array_equal(w[inside], a[inside])
    assert kinematics.wrap_angle(np.pi) == -np.pi
    s = np.array([kinematics.wrap_angle_scalar(float(v)) for v in a])
    assert np.all(s >= -np.pi) and np.all(s < np.pi)
    np.testing.assert_allclose(s, w, rtol=0, atol=1e-14)

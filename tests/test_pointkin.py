"""The scalar control-loop kinematics against the batch reference (falcon_twin.kinematics)."""

import numpy as np
import pytest
from conftest import random_usable_points

from falcon_twin import dynamics, kinematics
from falcon_twin.pointkin import PointKinematics


def test_inverse_and_jacobian_match_reference(preset):
    kin = PointKinematics(preset)
    pts = random_usable_points(preset, 40, seed=5)
    ref = kinematics.inverse(preset, pts)
    J_ref = kinematics.jacobian(preset, xyz=pts)
    for k, p in enumerate(pts):
        ik = kin.inverse(p)
        np.testing.assert_allclose(ik.theta1, ref.theta1[k], atol=1e-13)
        np.testing.assert_allclose(ik.theta2, ref.theta2[k], atol=1e-13)
        np.testing.assert_allclose(ik.theta3, ref.theta3[k], atol=1e-13)
        assert kin.within_limits(ik) == bool(ref.within_limits[k])
        np.testing.assert_allclose(kin.jacobian(p), J_ref[k], rtol=1e-10, atol=1e-14)


def test_unreachable_point_gives_none(preset):
    kin = PointKinematics(preset)
    assert kin.inverse([0.0, 0.0, 5.0]) is None
    assert kin.jacobian([0.0, 0.0, 5.0]) is None


def test_track_recovers_position_from_nearby_guess(preset):
    kin = PointKinematics(preset)
    pts = random_usable_points(preset, 30, seed=6)
    th = kinematics.inverse(preset, pts).theta1
    rng = np.random.default_rng(0)
    for k, p in enumerate(pts):
        res = kin.track(th[k], p + rng.normal(scale=1e-4, size=3))
        assert res is not None
        xyz, J = res
        np.testing.assert_allclose(xyz, p, atol=1e-10)
        np.testing.assert_allclose(J, kinematics.jacobian(preset, xyz=p), rtol=1e-8, atol=1e-12)


def test_track_reports_failure_instead_of_wrong_answer(preset):
    kin = PointKinematics(preset)
    p = random_usable_points(preset, 1, seed=7)[0]
    th = kinematics.inverse(preset, p).theta1
    assert kin.track(th + 3.0, p) is None  # no assembled pose near the guess
    with pytest.raises(TypeError):
        kin.track(None, p)


def test_gravity_matches_eq42_reference(preset):
    kin = PointKinematics(preset)
    for p in random_usable_points(preset, 20, seed=8):
        np.testing.assert_allclose(kin.gravity(p), dynamics.gravity(preset, xyz=p),
                                   rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("gravity", [(9.81, 0.0, 0.0), (0.0, -9.81, 0.0), (2.0, -3.0, -8.9)])
def test_gravity_honours_a_tilted_gravity_vector(preset, gravity):
    """A robot mounted on a wall or a tilted stand: the scalar torques follow the batch eq 42
    for any gravity direction, not only -z."""
    kin = PointKinematics(preset)
    pts = random_usable_points(preset, 20, seed=9)
    ref = dynamics.gravity(preset, xyz=pts, gravity=gravity)
    for k, p in enumerate(pts):
        G = kin.gravity(p, gravity=gravity)
        np.testing.assert_allclose(G, ref[k], rtol=1e-10, atol=1e-14)
    # and the tilted torques are not the -z ones (the direction reaches the result)
    assert not np.allclose(kin.gravity(pts[0], gravity=gravity), kin.gravity(pts[0]))


def test_default_gravity_is_dynamics_default(preset):
    kin = PointKinematics(preset)
    p = random_usable_points(preset, 1, seed=10)[0]
    np.testing.assert_array_equal(kin.gravity(p), kin.gravity(p, gravity=dynamics.GRAVITY))
    np.testing.assert_array_equal(kin.gravity(p, gravity=(0.0, 0.0, -9.81)), kin.gravity(p))

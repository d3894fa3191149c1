"""Safety layer: limits, clipping and refusals, fixtures, emergency stop; the drive inverse."""

import logging

import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics, motor, workspace
from falcon_twin.control import (
    SafetyConfig,
    SafetyLayer,
    check_fixture,
    default_fixture,
    drive,
)
from falcon_twin.regions import Box, HalfSpace, Sphere


@pytest.fixture(scope="module")
def params():
    return FalconParams.preset("original")


@pytest.fixture(scope="module")
def home(params):
    return workspace.home_position(params)


# -- drive inverse ---------------------------------------------------------------------------
def test_torque_to_duty_inverts_the_motor_model(params):
    rng = np.random.default_rng(0)
    tau = rng.uniform(-0.3, 0.3, 200)
    w = rng.uniform(-5.0, 5.0, 200)
    duty = drive.torque_to_duty(params, tau, w)
    inside = np.abs(duty) < 1.0
    assert inside.mean() > 0.9
    np.testing.assert_allclose(motor.joint_torque(params, duty, w)[inside], tau[inside],
                               rtol=1e-12, atol=1e-15)


def test_torque_to_duty_respects_current_limit(params):
    lim = drive.torque_limit(params)
    duty = drive.torque_to_duty(params, np.array([10.0, -10.0]), np.zeros(2))
    np.testing.assert_allclose(motor.joint_torque(params, duty, np.zeros(2)), [lim, -lim])


def test_torque_beyond_the_limit_gets_the_limit_torques_duty(params):
    """The documented clipping order: torque to the current limit first, then duty to [-1, 1]."""
    lim = drive.torque_limit(params)
    w = np.array([0.0, 3.0, -3.0, 0.0, 50.0, -50.0])
    tau = np.array([10.0, 10.0, -10.0, -10.0, 10.0, -10.0])
    duty = drive.torque_to_duty(params, tau, w)
    np.testing.assert_array_equal(duty, drive.torque_to_duty(params, np.sign(tau) * lim, w))
    unclipped = (params.R_m * tau / (params.cable_ratio * params.k_t)) / params.supply_voltage
    assert np.all(np.abs(duty[:4]) < np.abs(unclipped[:4]))  # not the duty of 10 N m
    assert np.all(np.abs(duty) <= 1.0)
    fast = motor.no_load_speed(params)
    np.testing.assert_array_equal(drive.torque_to_duty(params, [lim, -lim], [fast, -fast]),
                                  [1.0, -1.0])  # the back-EMF needs the whole supply


# -- limits ----------------------------------------------------------------------------------
def test_duty_limit_clips_and_reports(params):
    safety = SafetyLayer(params, SafetyConfig(duty_limit=0.3))
    out = safety.duty([0.5, -0.9, 0.1], np.zeros(3))
    np.testing.assert_allclose(out, [0.3, -0.3, 0.1])
    assert safety.counts["duty"] == 1
    assert safety.events[-1].kind == "duty" and safety.events[-1].action == "clipped"


def test_torque_limit_clips_through_the_motor_model(params):
    safety = SafetyLayer(params, SafetyConfig(torque_limit=0.05))
    w = np.array([1.0, -2.0, 0.0])
    duty = drive.torque_to_duty(params, np.array([0.2, -0.2, 0.01]), w)
    out = safety.duty(duty, w)
    np.testing.assert_allclose(drive.duty_to_torque(params, out, w), [0.05, -0.05, 0.01],
                               atol=1e-12)
    assert safety.counts["torque"] == 1


def test_velocity_limit_removes_torque_along_the_motion_only(params):
    safety = SafetyLayer(params, SafetyConfig(joint_velocity_limit=5.0, estop_velocity=20.0))
    w = np.array([8.0, 8.0, 1.0])
    tau = np.array([0.1, -0.1, 0.1])  # joint 1 accelerates (refused), 2 brakes, 3 is slow
    out = safety.duty(drive.torque_to_duty(params, tau, w), w)
    np.testing.assert_allclose(drive.duty_to_torque(params, out, w), [0.0, -0.1, 0.1],
                               atol=1e-12)
    assert safety.counts["velocity"] == 1


def test_estop_latches_zero_until_reset(params):
    safety = SafetyLayer(params, SafetyConfig(joint_velocity_limit=5.0, estop_velocity=10.0))
    out = safety.duty([0.1, 0.1, 0.1], [0.0, 12.0, 0.0], time=1.5)
    np.testing.assert_array_equal(out, np.zeros(3))
    assert safety.estopped and "joint speed" in safety.estop_reason
    np.testing.assert_array_equal(safety.duty([0.1, 0.1, 0.1], np.zeros(3)), np.zeros(3))
    safety.reset()
    np.testing.assert_allclose(safety.duty([0.1, 0.1, 0.1], np.zeros(3)), [0.1, 0.1, 0.1])
    assert safety.events[0].kind == "estop" and safety.events[0].time == 1.5


def test_manual_estop_and_non_finite_input(params):
    safety = SafetyLayer(params)
    safety.emergency_stop("operator pressed the button")
    np.testing.assert_array_equal(safety.duty([0.2, 0.2, 0.2], np.zeros(3)), np.zeros(3))
    safety.reset()
    np.testing.assert_array_equal(safety.duty([0.2, np.nan, 0.2], np.zeros(3)), np.zeros(3))
    assert safety.estopped and "non-finite" in safety.estop_reason


def test_events_are_logged_once_per_episode(params, caplog):
    safety = SafetyLayer(params, SafetyConfig(duty_limit=0.3))
    with caplog.at_level(logging.WARNING, logger="falcon_twin.safety"):
        for _ in range(5):
            safety.duty([0.5, 0.0, 0.0], np.zeros(3))
        safety.duty([0.1, 0.0, 0.0], np.zeros(3))  # episode ends
        safety.duty([0.5, 0.0, 0.0], np.zeros(3))  # a new one starts
    assert safety.counts["duty"] == 6
    assert sum("duty" in r.message for r in caplog.records) == 2


# -- fixtures --------------------------------------------------------------------------------
def test_fixture_outside_the_usable_workspace_is_rejected(params, home):
    with pytest.raises(ValueError, match="usable workspace"):
        SafetyLayer(params, SafetyConfig(fixture=Sphere(home, 0.5)))
    with pytest.raises(ValueError, match="usable workspace"):
        check_fixture(params, Box(home - [0.2, 0.2, 0.01], home + [0.2, 0.2, 0.01]))
    check_fixture(params, Box(home - [0.03, 0.03, 0.02], home + [0.03, 0.03, 0.02]))


def test_default_fixture_is_usable_and_holds_the_thesis_ellipse(params, home):
    f = default_fixture(params)
    assert np.all(workspace.usable(params, f.surface_samples()))
    assert f.radius >= 0.045  # the 40 mm ellipse fits with margin


@pytest.mark.parametrize("shape", ["box", "sphere"])
def test_targets_outside_are_clipped_or_refused(params, home, shape):
    f = (Box(home - 0.03, home + 0.03) if shape == "box"
         else Sphere(home, 0.03))
    clip = SafetyLayer(params, SafetyConfig(fixture=f, fixture_mode="clip"))
    refuse = SafetyLayer(params, SafetyConfig(fixture=f, fixture_mode="refuse"))
    inside = home + [0.01, 0.0, 0.0]
    outside = home + [0.05, 0.0, 0.0]
    np.testing.assert_array_equal(clip.target(inside), inside)
    got = clip.target(outside)
    np.testing.assert_allclose(got, home + [0.03, 0.0, 0.0])
    assert clip.counts["fixture_target"] == 1
    assert refuse.target(outside) is None
    assert refuse.events[-1].action == "refused"


def test_force_pushing_out_of_the_fixture_is_removed(params, home):
    f = Sphere(home, 0.03)
    safety = SafetyLayer(params, SafetyConfig(fixture=f, fixture_mode="clip"))
    x = home + [0.03, 0.0, 0.0]  # on the boundary, outward normal +x
    J = kinematics.jacobian(params, xyz=x)
    F = np.array([2.0, 1.0, 0.5])  # pushes out along +x, and along y and z
    w = np.zeros(3)
    duty = drive.torque_to_duty(params, J.T @ F, w)
    out = safety.duty(duty, w, xyz=x, jacobian=J)
    F_out = np.linalg.solve(J.T, drive.duty_to_torque(params, out, w))
    np.testing.assert_allclose(F_out, [0.0, 1.0, 0.5], atol=1e-9)
    # a force pulling back inside passes untouched
    duty_in = drive.torque_to_duty(params, J.T @ np.array([-2.0, 1.0, 0.0]), w)
    np.testing.assert_array_equal(safety.duty(duty_in, w, xyz=x, jacobian=J), duty_in)


def test_refuse_mode_zeroes_a_force_pushing_out(params, home):
    f = Box(home - 0.03, home + 0.03)
    safety = SafetyLayer(params, SafetyConfig(fixture=f, fixture_mode="refuse"))
    x = home + [0.0, 0.0, 0.031]  # just beyond the top face
    J = kinematics.jacobian(params, xyz=x)
    w = np.zeros(3)
    duty = drive.torque_to_duty(params, J.T @ np.array([0.0, 0.0, 1.0]), w)
    out = safety.duty(duty, w, xyz=x, jacobian=J)
    np.testing.assert_allclose(drive.duty_to_torque(params, out, w), 0.0, atol=1e-12)
    assert safety.events[-1].kind == "fixture_force" and safety.events[-1].action == "refused"


def test_far_outside_the_fixture_stops(params, home):
    f = Sphere(home, 0.03)
    safety = SafetyLayer(params, SafetyConfig(fixture=f, estop_margin=0.01))
    x = home + [0.0, 0.045, 0.0]
    out = safety.duty([0.1, 0.1, 0.1], np.zeros(3), xyz=x,
                      jacobian=kinematics.jacobian(params, xyz=x))
    np.testing.assert_array_equal(out, np.zeros(3))
    assert safety.estopped and "outside the fixture" in safety.estop_reason


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"duty_limit": 1.5}, "duty_limit"),
        ({"torque_limit": -1.0}, "torque_limit"),
        ({"joint_velocity_limit": 10.0, "estop_velocity": 5.0}, "estop_velocity"),
        ({"fixture_mode": "ignore"}, "fixture_mode"),
        ({"fixture": HalfSpace((0, 0, 0.1), (0, 0, 1))}, "bounded region"),
    ],
)
def test_bad_config_raises(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SafetyConfig(**kwargs)

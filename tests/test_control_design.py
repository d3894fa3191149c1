"""Velocity-loop design from the linear joint model, and the reference trajectories."""

import math

import control as ct
import numpy as np
import pytest

from falcon_twin import FalconParams, dynamics, workspace
from falcon_twin.control import design, trajectory


@pytest.fixture(scope="module")
def params():
    return FalconParams.preset("original")


def test_joint_model_uses_mass_matrix_diagonal_and_back_emf(params):
    jm = design.joint_model(params, 1)
    home = workspace.home_position(params)
    assert jm.inertia == pytest.approx(dynamics.mass_matrix(params, xyz=home)[1, 1])
    n, kt, R = params.cable_ratio, params.k_t, params.R_m
    assert jm.damping == pytest.approx(n**2 * params.c_d + n**2 * kt**2 / R)
    # DC gain: full duty reaches the no-load speed V / (k_t n) when c_d is negligible
    assert jm.gain == pytest.approx(params.supply_voltage / (kt * n), rel=0.05)


@pytest.mark.parametrize("pm, gm", [(60.0, 10.0), (45.0, 6.0)])
def test_tuned_pi_meets_its_margins(params, pm, gm):
    d = design.tune_pi(design.joint_model(params, 0), phase_margin=pm, gain_margin=gm)
    assert d.kp > 0 and d.ki > 0
    # independent check with python-control's own margin computation
    g, p, *_ = ct.stability_margins(design.loop_transfer(d.model, d.kp, d.ki), method="frd")
    assert p == pytest.approx(pm, abs=0.5)
    assert 20 * math.log10(g) >= gm - 0.1
    assert 0 < d.rise_time < d.settling_time < 1.0
    t, w, w_est = d.step_response(0.6)
    assert w[-1] == pytest.approx(1.0, abs=0.02)  # the integrator removes the offset


def test_smaller_phase_margin_gives_more_overshoot(params):
    jm = design.joint_model(params, 0)
    a = design.tune_pi(jm, phase_margin=70.0)
    b = design.tune_pi(jm, phase_margin=40.0, gain_margin=5.0)
    assert b.overshoot > a.overshoot


def test_impossible_margins_raise(params):
    with pytest.raises(ValueError, match="no PI meets"):
        design.tune_pi(design.joint_model(params, 0), phase_margin=60.0, gain_margin=80.0)
    with pytest.raises(ValueError, match="phase_margin"):
        design.tune_pi(design.joint_model(params, 0), phase_margin=95.0)
    with pytest.raises(ValueError, match="joint"):
        design.joint_model(params, 3)


# -- trajectories ------------------------------------------------------------------------------
def test_thesis_ellipse_matches_fig19(params):
    e = trajectory.thesis_ellipse(params)
    c = workspace.home_position(params)
    t = np.linspace(0.0, 12.0, 7)
    x, v = e(t)
    expected = np.stack([40 * np.cos(0.5 * t), 40 * np.sin(0.5 * t), 0.05 * np.sin(0.5 * t)], -1)
    np.testing.assert_allclose((x - c) * 1e3, expected, atol=1e-12)
    # velocity is the time derivative (central differences)
    h = 1e-6
    fd = (e(t + h)[0] - e(t - h)[0]) / (2 * h)
    np.testing.assert_allclose(v, fd, atol=1e-8)
    assert e.duration == pytest.approx(4 * math.pi)


def test_lead_in_is_continuous_and_rests_at_its_ends(params):
    home = workspace.home_position(params)
    e = trajectory.thesis_ellipse(params)
    seq = trajectory.with_lead_in(e, home, duration=2.0)
    x0, v0 = seq(0.0)
    np.testing.assert_allclose(x0, home)
    np.testing.assert_allclose(v0, 0.0, atol=1e-15)
    xa, _ = seq(2.0 - 1e-9)
    xb, _ = seq(2.0)
    np.testing.assert_allclose(xa, xb, atol=1e-9)
    np.testing.assert_allclose(seq(5.0)[0], e(3.0)[0])
    assert seq.duration == pytest.approx(2.0 + e.duration)


def test_trajectory_bad_input():
    with pytest.raises(ValueError, match="omega"):
        trajectory.Ellipse(center=np.zeros(3), omega=0.0)
    with pytest.raises(ValueError, match="center"):
        trajectory.Ellipse(center=[0.0, 0.0])
    with pytest.raises(ValueError, match="infinite duration"):
        trajectory.Sequence((trajectory.Dwell(np.zeros(3)), trajectory.Dwell(np.zeros(3))))


def test_open_lead_in_binds_to_the_measured_start(params):
    e = trajectory.thesis_ellipse(params)
    seq = trajectory.with_lead_in(e, None, duration=1.0)
    with pytest.raises(ValueError, match="open start"):
        seq(0.0)
    start = workspace.home_position(params) + [0.0, 0.01, -0.02]
    bound = seq.bind_start(start)
    np.testing.assert_allclose(bound(0.0)[0], start)
    np.testing.assert_allclose(bound(1.0)[0], e(0.0)[0])
    assert bound.bind_start(start + 1.0) is not None  # already bound: unchanged
    np.testing.assert_allclose(bound.bind_start(start + 1.0)(0.0)[0], start)

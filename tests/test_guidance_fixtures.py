"""Virtual fixtures as force laws, and the controller that renders them through the safety
layer: directions, caps, regions, the hold's engagement and release."""

import numpy as np
import pytest

from falcon_twin import kinematics, workspace
from falcon_twin.backends.base import State
from falcon_twin.control import SafetyLayer, drive
from falcon_twin.control.velocity_loop import angle_to_counts
from falcon_twin.guidance import (
    ForbiddenWalls,
    GuidanceController,
    GuidanceField,
    HoldAtTarget,
    Transparent,
)
from falcon_twin.params import FalconParams
from falcon_twin.regions import Box, HalfSpace, Sphere

DT = 1e-3
RNG_SEED = 1234


def _random_points(rng, n, scale=0.05):
    return rng.uniform(-scale, scale, (n, 3))


def test_transparent_is_no_force():
    assert np.array_equal(Transparent().force(np.ones(3), np.ones(3), DT), np.zeros(3))


def test_guidance_pulls_toward_target_and_respects_cap():
    rng = np.random.default_rng(RNG_SEED)
    target = np.array([0.0, 0.0, 0.12])
    for k in range(300):
        g = GuidanceField(stiffness=rng.uniform(100, 5000), damping=0.0, integral=0.0,
                          force_limit=rng.uniform(0.5, 8.0),
                          path_stiffness=rng.uniform(100, 5000))
        start = target + _random_points(rng, 1)[0]
        g.set_target(target, start)
        x = target + _random_points(rng, 1)[0]
        F = g.force(x, np.zeros(3), DT)
        assert np.linalg.norm(F) <= g.force_limit * (1 + 1e-12)
        assert F @ (target - x) > 0, k  # pulls toward the target
        # with damping and any velocity the cap still holds
        g2 = GuidanceField(damping=50.0, force_limit=g.force_limit)
        g2.set_target(target, start)
        v = rng.normal(0, 1.0, 3)
        assert np.linalg.norm(g2.force(x, v, DT)) <= g2.force_limit * (1 + 1e-12)


def test_guidance_path_decomposition():
    # Stiff across the path, soft along it: the force is mostly toward the line.
    g = GuidanceField(stiffness=100.0, path_stiffness=4000.0, damping=0.0, integral=0.0,
                      force_limit=100.0)
    start, target = np.zeros(3), np.array([0.1, 0.0, 0.0])
    g.set_target(target, start)
    x = np.array([0.05, 0.002, 0.0])  # halfway, 2 mm off the path
    F = g.force(x, np.zeros(3), DT)
    assert np.allclose(F, [100.0 * 0.05, -4000.0 * 0.002, 0.0])
    # damping opposes the velocity
    gd = GuidanceField(damping=10.0, integral=0.0)
    gd.set_target(target, start)
    assert np.allclose(gd.force(target, np.array([0.01, 0, 0]), DT), [-0.1, 0, 0])


def test_guidance_integral_acts_only_in_capture_radius():
    target = np.array([0.0, 0.0, 0.12])
    g = GuidanceField(stiffness=1000.0, damping=0.0, integral=1e4, capture_radius=0.003)
    g.set_target(target, target + [0.02, 0, 0])
    far = target + [0.01, 0, 0]
    f1, f2 = g.force(far, np.zeros(3), DT), g.force(far, np.zeros(3), DT)
    assert np.array_equal(f1, f2)  # no integration outside the capture radius
    near = target + [0.001, 0, 0]
    forces = [g.force(near, np.zeros(3), DT)[0] for _ in range(100)]
    assert np.all(np.diff(forces) < 0)  # grows toward the target (-x) every period
    assert forces[-1] == pytest.approx(-1.0 - 1e4 * 0.001 * DT * 100, rel=1e-9)


def _numeric_gradient(region, x, h=1e-7):
    return np.array([(region.signed_distance(x + h * e) - region.signed_distance(x - h * e))
                     / (2 * h) for e in np.eye(3)])


@pytest.mark.parametrize("region", [
    Sphere([0.0, 0.0, 0.12], 0.01),
    Box([-0.01, -0.02, 0.1], [0.01, 0.0, 0.13]),
    HalfSpace([0.0, 0.0, 0.14], [0.0, 0.0, -1.0]),
])
def test_region_distance_and_outward_normal(region):
    rng = np.random.default_rng(RNG_SEED)
    pts = np.array([0.0, -0.01, 0.12]) + rng.uniform(-0.03, 0.03, (400, 3))
    for x in pts:
        s = region.signed_distance(x)
        n = region.normal(x)
        assert np.linalg.norm(n) == pytest.approx(1.0)
        grad = _numeric_gradient(region, x)
        if abs(s) > 1e-4 and np.linalg.norm(grad) > 0.99:  # away from box edges/medial planes
            assert np.allclose(n, grad, atol=1e-5)  # normal = gradient of the distance
        assert region.contains(x) == (s < 0)


def test_walls_push_out_of_regions_and_respect_cap():
    rng = np.random.default_rng(RNG_SEED)
    regions = [Sphere([0.0, 0.0, 0.12], 0.01), HalfSpace([0, 0, 0.15], [0, 0, -1])]
    walls = ForbiddenWalls(regions, stiffness=4000.0, thickness=0.003, damping=20.0,
                           lookahead=0.0, force_limit=9.0)
    for x in np.array([0.0, 0.0, 0.13]) + rng.uniform(-0.03, 0.03, (2000, 3)):
        v = rng.normal(0, 0.2, 3)
        F = walls.force(x, v, DT)
        assert np.linalg.norm(F) <= walls.force_limit * (1 + 1e-12)
        clear = [r.signed_distance(x) for r in regions]
        if min(clear) >= walls.thickness:
            assert np.array_equal(F, np.zeros(3))
        F0 = walls.force(x, np.zeros(3), DT)
        for r, s in zip(regions, clear, strict=True):
            if s < walls.thickness and all(c >= walls.thickness for c in clear if c != s):
                assert F0 @ r.normal(x) > 0  # the one touched wall pushes outwards
    # deeper into the layer, stronger; damping only against the approach
    sphere = ForbiddenWalls([regions[0]], stiffness=4000.0, thickness=0.003, damping=20.0,
                            lookahead=0.0)
    n = np.array([1.0, 0.0, 0.0])
    x1, x2 = regions[0].center + 0.012 * n, regions[0].center + 0.011 * n
    assert np.linalg.norm(sphere.force(x2, 0 * n, DT)) > np.linalg.norm(sphere.force(x1, 0 * n,
                                                                                     DT))
    approaching, leaving = sphere.force(x1, -0.1 * n, DT), sphere.force(x1, 0.1 * n, DT)
    assert approaching[0] == pytest.approx(4.0 + 2.0) and leaving[0] == pytest.approx(4.0)
    # lookahead: a fast approach meets the wall earlier (predicted distance s + T v_in)
    ahead = ForbiddenWalls([regions[0]], stiffness=4000.0, thickness=0.003, damping=20.0,
                           lookahead=0.03, force_limit=100.0)
    x0 = regions[0].center + 0.014 * n  # 4 mm from the sphere: outside the 3 mm layer
    assert np.array_equal(ahead.force(x0, np.zeros(3), DT), np.zeros(3))
    assert np.array_equal(ahead.force(x0, 0.1 * n, DT), np.zeros(3))  # leaving
    F = ahead.force(x0, -0.1 * n, DT)  # approaching at 0.1 m/s: predicted 1 mm into the layer
    assert F[0] == pytest.approx(4000.0 * 0.002 + 20.0 * 0.1)


def test_hold_engages_holds_and_releases():
    target = np.array([0.0, 0.0, 0.12])
    h = HoldAtTarget(stiffness=3000.0, damping=0.0, integral=0.0, capture_radius=0.0015,
             capture_time=0.01, release_force=4.0, release_time=0.005, force_limit=6.0)
    h.set_target(target, target + [0.02, 0, 0])
    assert np.array_equal(h.force(target + [0.01, 0, 0], np.zeros(3), DT), np.zeros(3))
    x = target + [0.001, 0, 0]
    for _ in range(10):
        h.force(x, np.zeros(3), DT)
    assert h.engaged
    F = h.force(x, np.zeros(3), DT)
    assert np.allclose(F, [-3.0, 0, 0])  # toward the anchor, k * 1 mm
    # a push deflecting the probe by 1.5 mm (4.5 N > 4 N) for release_time releases it
    pushed = target + [0.0015, 0, 0]
    forces = [h.force(pushed, np.zeros(3), DT) for _ in range(10)]
    assert not h.engaged and h.spent
    assert np.array_equal(forces[-1], np.zeros(3))
    assert all(np.linalg.norm(f) <= h.force_limit for f in forces)
    for _ in range(20):  # spent: no re-engagement at the same target
        h.force(target, np.zeros(3), DT)
    assert not h.engaged
    nxt = target + [0.01, 0, 0]
    h.set_target(nxt, target)
    for _ in range(12):
        h.force(nxt, np.zeros(3), DT)
    assert h.engaged and np.array_equal(h.anchor, nxt)
    with pytest.raises(ValueError, match="release_force"):
        HoldAtTarget(release_force=8.0, force_limit=6.0)


def _state_at(params, xyz):
    th = kinematics.inverse_point(params, xyz).theta1
    counts = angle_to_counts(params, th)
    theta1 = counts / params.counts_per_radian
    return State(0.0, counts, theta1, np.zeros(3)), theta1


@pytest.mark.parametrize("preset", ["original", "optimized"])
def test_controller_renders_tau_equals_JT_F(preset):
    p = FalconParams.preset(preset)
    home = workspace.home_position(p)
    target = home + np.array([0.004, -0.003, 0.002])
    g = GuidanceField(stiffness=500.0, damping=0.0, integral=0.0, force_limit=5.0)
    c = GuidanceController(p, DT, target[None], guidance=g, gravity_compensation=False,
                           friction_compensation=0.0)
    state, theta1 = _state_at(p, home)
    c.reset(state)
    cmd = c.update(state)
    x = c.telemetry["x_est"]
    F = c.telemetry["force"]
    assert np.allclose(F, 500.0 * (target - x))
    J = kinematics.jacobian(p, xyz=x)
    tau = drive.duty_to_torque(p, cmd.value, np.zeros(3))
    assert np.allclose(tau, J.T @ F, atol=1e-9)  # tau = J^T F (eq 21)


def test_controller_output_goes_through_safety_layer():
    p = FalconParams.preset("original")
    home = workspace.home_position(p)
    safety = SafetyLayer(p)
    c = GuidanceController(p, DT, (home + [0.01, 0, 0])[None], guidance=GuidanceField(),
                           safety=safety)
    state, _ = _state_at(p, home)
    c.reset(state)
    assert np.any(c.update(state).value != 0)
    safety.emergency_stop("test")
    assert np.array_equal(c.update(state).value, np.zeros(3))
    assert safety.counts.get("estop") == 1


def test_controller_advances_through_targets():
    p = FalconParams.preset("original")
    home = workspace.home_position(p)
    targets = home + np.array([[0.01, 0, 0], [-0.01, 0, 0]])
    g = GuidanceField(integral=0.0)
    c = GuidanceController(p, DT, targets, guidance=g)
    state, _ = _state_at(p, home)
    c.reset(state)
    assert np.array_equal(c.target, targets[0]) and np.array_equal(g.target, targets[0])
    c.advance()
    assert np.array_equal(g.target, targets[1])
    c.advance()
    assert c.finished and c.target is None
    c.update(state)
    assert np.all(np.isnan(c.telemetry["target"]))
    assert np.array_equal(c.telemetry["force_target"], np.zeros(3))
    with pytest.raises(ValueError, match="targets"):
        GuidanceController(p, DT, np.zeros((0, 3)))

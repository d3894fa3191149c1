"""The rendered force checked in simulation (falcon_twin.experiments.force_check)."""

from pathlib import Path

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.control import drive
from falcon_twin.experiments import force_check as fc
from falcon_twin.guidance import force_capacity


@pytest.fixture(scope="module")
def optimized():
    return FalconParams.preset("optimized")


def test_weakest_direction_is_the_smallest_directional_capacity(optimized):
    xyz = fc.covered_poses(optimized, 1, seed=3)[0]
    u, f = fc.weakest_direction(optimized, xyz)
    assert f == pytest.approx(force_capacity(optimized, xyz), rel=1e-12)
    assert fc.directional_capacity(optimized, xyz, u) == pytest.approx(f, rel=1e-9)
    dirs = np.random.default_rng(0).normal(size=(200, 3))
    others = [fc.directional_capacity(optimized, xyz, d) for d in dirs]
    assert min(others) > f  # no random direction is weaker than the weakest one
    # gravity helps the push along -u: the motors hold more that way
    assert fc.directional_capacity(optimized, xyz, -u) > f


def test_directional_capacity_refuses_a_zero_direction(optimized):
    with pytest.raises(ValueError, match="non-zero"):
        fc.directional_capacity(optimized, fc.covered_poses(optimized, 1)[0], [0, 0, 0])


def test_covered_poses_are_usable(optimized):
    from falcon_twin import workspace

    poses = fc.covered_poses(optimized, 5, seed=1)
    assert poses.shape == (5, 3)
    assert workspace.usable(optimized, poses).all()


def test_the_lumped_robot_gives_way_at_the_analytic_force(optimized):
    """Published (docs/guidance.md, `falcon-twin force-check --robot optimized --poses 3`): the
    lumped model gives way at 0.99-1.04 x the analytic figure; the realistic one at 0.81-0.92
    x (its knee pieces add gravity torque eq 42 does not have)."""
    poses = fc.covered_poses(optimized, 3)[[2]]  # the weakest of the three, 0.81 N
    m = fc.check_force(optimized, poses)
    assert m["status"] == "ok", m.get("reason")
    lumped = m["models"]["lumped"]["pushes"][0]
    assert 0.95 <= lumped["ratio"] <= 1.06
    real = m["models"]["realistic"]["pushes"][0]
    assert 0.75 <= real["ratio"] <= 0.88


def test_a_push_the_motors_hold_is_reported_not_passed(optimized):
    """A ramp that stops at half the analytic figure never makes the robot give way: the
    check must say FAILED with the reason, not pass it."""
    xyz = fc.covered_poses(optimized, 3)[2]
    m = fc.check_force(optimized, [xyz], mass_models=("lumped",), overload=0.5, ramp_time=1.0)
    assert m["status"] == "failed"
    assert "without giving way" in m["reason"] and "mm)" in m["reason"]
    push = m["models"]["lumped"]["pushes"][0]
    assert push["give_way_N"] is None
    assert push["held_N"] == pytest.approx(0.5 * push["analytic_N"], rel=0.01)
    assert "FAILED" in fc.format_report(m)


DESIGN_PICK = Path(__file__).resolve().parents[1] / "models" / "designs" / "pick.toml"


def test_the_designers_force_figure_holds_in_simulation_on_its_pick():
    """The designer's force map of its pick (``falcon-twin design``, probe mass as a point
    payload) at the worst covered pose and at the pose of median force: the analytic figure
    here equals the map's, and the simulated robot gives way there within 15 %."""
    from falcon_twin.data import default_cloud_xyz
    from falcon_twin.optimize.design.evaluate import point_maps
    from falcon_twin.optimize.design.problem import Settings, pack_params

    pick = FalconParams.load(DESIGN_PICK)
    s = Settings()
    cloud = default_cloud_xyz()
    maps = point_maps(cloud, pack_params(pick, probe=True), det_margin=s.det_margin,
                      gravity=s.gravity, tau_max=drive.torque_limit(pick),
                      f_target=s.f_target)
    force = np.where(maps.good, maps.force, np.inf)
    worst = int(np.argmin(force))
    median = int(np.argsort(force)[int(maps.good.sum()) // 2])
    loaded = fc.with_payload(pick, pick.probe_mass)
    poses = cloud[[worst, median]] + [0.0, 0.0, pick.mount_z]  # eq 45
    for k, xyz in zip((worst, median), poses, strict=True):
        _, f = fc.weakest_direction(loaded, xyz)
        assert f == pytest.approx(maps.force[k], rel=1e-6)
    m = fc.check_force(loaded, poses, mass_models=("lumped",))
    assert m["status"] == "ok", m.get("reason")

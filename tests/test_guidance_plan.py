"""Biopsy plans: the 12-core template, files, and validation against the usable workspace."""

import numpy as np
import pytest

from falcon_twin import kinematics, workspace
from falcon_twin.guidance.plan import (
    BiopsyPlan,
    PlanError,
    Target,
    check_plan,
    load_plan,
    twelve_core,
    validate_plan,
)
from falcon_twin.params import FalconParams


@pytest.fixture(scope="module")
def original():
    return FalconParams.preset("original")


@pytest.mark.parametrize("preset", ["original", "optimized", "novint"])
def test_twelve_core_is_usable_about_home(preset):
    p = FalconParams.preset(preset)
    plan = validate_plan(twelve_core(params=p), p)
    assert len(plan) == 12 and len(set(plan.names)) == 12
    home = workspace.home_position(p)
    assert np.allclose(plan.positions.mean(axis=0)[[0, 2]], home[[0, 2]], atol=1e-12)
    assert np.all(workspace.usable(p, plan.positions))
    assert np.allclose(np.linalg.norm(plan.axes, axis=1), 1.0)
    # right side at +x, left at -x; lateral cores tilt outwards
    right = np.array([n.startswith("R") for n in plan.names])
    assert np.all(plan.positions[right, 0] > home[0]) and np.all(plan.positions[~right, 0] < 0)
    lat = np.array(["lat" in n for n in plan.names])
    assert np.all(np.sign(plan.axes[lat, 0]) == np.sign(plan.positions[lat, 0]))


@pytest.mark.parametrize("suffix", [".toml", ".csv"])
def test_file_round_trip(tmp_path, original, suffix):
    plan = twelve_core(params=original)
    path = plan.save(tmp_path / f"plan{suffix}")
    back = load_plan(path)
    assert back.names == plan.names
    assert np.allclose(back.positions, plan.positions, atol=1e-9)
    assert np.allclose(back.axes, plan.axes, atol=1e-8)


def test_csv_without_axis_defaults_to_z(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("name,x,y,z\nA,0,0,120\nB,5,0,125\n")
    plan = load_plan(path)
    assert plan.names == ["A", "B"]
    assert np.allclose(plan.positions[1], [0.005, 0.0, 0.125])
    assert np.allclose(plan.axes, [[0, 0, 1], [0, 0, 1]])


def test_validation_names_every_unusable_target(original):
    good = twelve_core(params=original)
    bad = [Target("far", [0.3, 0.0, 0.1]), Target("behind", [0.0, 0.0, -0.05]),
           Target("low", [0.0, 0.0, 0.035])]
    plan = BiopsyPlan(good.targets[:2] + tuple(bad), name="mixed")
    problems = check_plan(plan, original)
    assert [p.name for p in problems] == ["far", "behind", "low"]
    with pytest.raises(PlanError) as exc:
        validate_plan(plan, original)
    msg = str(exc.value)
    assert "3 of 5 targets" in msg
    assert "'far' at (300.00, 0.00, 100.00) mm" in msg
    assert "'behind' at (0.00, 0.00, -50.00) mm" in msg
    assert "'low' at (0.00, 0.00, 35.00) mm" in msg
    assert "eq 9" in msg  # the reason is given, not just "unreachable"


def test_validation_clearance_and_singularity_margin(original):
    # A point just inside the usable workspace on the axis: usable itself, but within the
    # clearance ball of the edge, or too close to the singular set for a larger margin.
    z = np.linspace(0.02, 0.2, 1801)
    pts = np.stack([0 * z, 0 * z, z], axis=-1)
    ok = workspace.usable(original, pts)
    z_edge = z[np.flatnonzero(ok)[0]]
    target = Target("edge", [0.0, 0.0, z_edge + 0.001])
    plan = BiopsyPlan((target,))
    assert check_plan(plan, original, clearance=0.0, det_margin=workspace.DET_MARGIN) == []
    problems = check_plan(plan, original, clearance=0.005, det_margin=workspace.DET_MARGIN)
    assert len(problems) == 1 and "clearance 5 mm" in problems[0].reason
    det = abs(float(kinematics.det_Ar(original, target.position)))
    problems = check_plan(plan, original, clearance=0.0, det_margin=det * 1.5)
    assert len(problems) == 1 and "det A_r" in problems[0].reason
    with pytest.raises(ValueError, match="det_margin"):
        check_plan(plan, original, det_margin=0.0)
    with pytest.raises(ValueError, match="clearance"):
        check_plan(plan, original, clearance=-1.0)


@pytest.mark.parametrize("text, match", [
    ("name = 'x'\n", "no \\[\\[target\\]\\]"),
    ("[[target]]\nname = 'a'\n", "missing 'position'"),
    ("[[target]]\nname = 'a'\nposition = [1, 2]\n", "list of 3 numbers"),
    ("[[target]]\nname = 'a'\nposition = [1, 2, 3]\nspeed = 4\n", "unknown key 'speed'"),
    ("[[target]]\nname = 'a'\nposition = [1, 2, 3]\naxis = [0, 0, 0]\n", "axis must be non-zero"),
    ("colour = 1\n[[target]]\nposition = [1, 2, 3]\n", "unknown key 'colour'"),
    ("[[target]]\nname = 'a'\nposition = [1, 2, 3]\n[[target]]\nname = 'a'\n"
     "position = [1, 2, 4]\n", "repeated"),
    ("not toml [", "not valid TOML"),
])
def test_bad_toml_files(tmp_path, text, match):
    path = tmp_path / "p.toml"
    path.write_text(text)
    with pytest.raises(PlanError, match=match) as exc:
        load_plan(path)
    assert str(path) in str(exc.value)


@pytest.mark.parametrize("text, match", [
    ("name,x,y\nA,1,2\n", "missing 'z'"),
    ("name,x,y,z\nA,1,two,3\n", "row 2 \\('A'\\)"),
    ("name,x,y,z\n", "no target rows"),
])
def test_bad_csv_files(tmp_path, text, match):
    path = tmp_path / "p.csv"
    path.write_text(text)
    with pytest.raises(PlanError, match=match):
        load_plan(path)


def test_bad_paths_and_targets(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_plan(tmp_path / "missing.toml")
    (tmp_path / "p.json").write_text("{}")
    with pytest.raises(PlanError, match=".toml or .csv"):
        load_plan(tmp_path / "p.json")
    with pytest.raises(PlanError, match="position must be 3 finite"):
        Target("a", [0.0, np.nan, 0.1])
    with pytest.raises(PlanError, match="no target"):
        BiopsyPlan(())
    with pytest.raises(PlanError, match="lateral"):
        twelve_core([0, 0, 0.1], medial=0.02, lateral=0.01)


def test_template_about_the_pose_cloud_is_usable():
    from falcon_twin.data import default_cloud_xyz
    from falcon_twin.experiments.guidance import _plan_for, template_center

    p = FalconParams.preset("original")
    c = template_center(p, "cloud", cloud_z=0.1)
    assert np.allclose(c, default_cloud_xyz().mean(axis=0) + [0, 0, 0.1])  # eq 45 shift
    plan, regions = _plan_for(p, None, 4, "cloud", 0.1)
    assert len(plan) == 4 and np.all(workspace.usable(p, plan.positions))
    assert all(r.signed_distance(t.position) > 0 for r in regions for t in plan)
    with pytest.raises(ValueError, match="center"):
        template_center(p, "moon")


def test_guidance_plan_cli(tmp_path, capsys):
    from falcon_twin.cli import main

    path = tmp_path / "plan.csv"
    assert main(["guidance-plan", "--robot", "optimized", "--write", str(path)]) == 0
    assert main(["guidance-plan", "--robot", "optimized", "--check", str(path)]) == 0
    assert "all 12 targets usable" in capsys.readouterr().out
    # the optimized robot's template is out of the original robot's reach
    assert main(["guidance-plan", "--robot", "original", "--check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "cannot be used with robot 'original'" in err and "R-base-med" in err


def test_forbidden_regions_in_plan_files(tmp_path, original):
    from falcon_twin.regions import Box, HalfSpace, Sphere

    base = twelve_core(params=original)
    c = base.positions.mean(axis=0)
    regions = (Sphere(c + [0, 0, 0.006], 0.002), Box(c - 0.05, c - 0.04),
               HalfSpace(c + [0, 0, 0.02], [0.0, 0.0, -2.0]))
    plan = BiopsyPlan(base.targets, "with regions", regions=regions)
    back = load_plan(plan.save(tmp_path / "p.toml"))
    assert [type(r) for r in back.regions] == [type(r) for r in regions]
    assert np.allclose(back.regions[0].center, regions[0].center)
    assert back.regions[0].radius == pytest.approx(0.002)
    assert np.allclose(back.regions[1].high, regions[1].high)
    assert np.allclose(back.regions[2].normal_out, [0, 0, -1])
    assert back.subset(3).regions == back.regions
    with pytest.raises(PlanError, match="CSV cannot"):
        plan.save(tmp_path / "p.csv")
    # a target inside a region is an error naming the target and the region
    inside = BiopsyPlan(base.targets, regions=(Sphere(base[4].position, 0.001),))
    problems = check_plan(inside, original)
    assert [p.name for p in problems] == [base[4].name]
    assert "inside forbidden region 1 (Sphere" in problems[0].reason


@pytest.mark.parametrize("region, match", [
    ("type = 'cone'\n", "type must be one of"),
    ("type = 'sphere'\ncenter = [0, 0, 100]\n", "missing 'radius'"),
    ("type = 'sphere'\ncenter = [0, 0, 100]\nradius = -1\n", "radius must be positive"),
    ("type = 'box'\nlow = [0, 0, 0]\nhigh = [1, 1, 0]\n", "low < high"),
    ("type = 'halfspace'\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\nside = 1\n", "unknown key"),
])
def test_bad_regions_in_plan_files(tmp_path, region, match):
    path = tmp_path / "p.toml"
    path.write_text("[[target]]\nname = 'a'\nposition = [0, 0, 120]\n\n[[region]]\n" + region)
    with pytest.raises(PlanError, match=match) as exc:
        load_plan(path)
    assert "region 1" in str(exc.value)

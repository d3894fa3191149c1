"""The generated model of any accepted design stays in its working assembly mode.

Stops derived from the design's geometry (``falcon_twin.model.stops``), the base plate in
contact with the platform and the rods, and ``kinematics.forward``'s default guess at the home.
The drop-and-drive acceptance (``falcon_twin.experiments.working_mode.check_design``) runs
unpowered drops under gravity from random usable poses (within the model's stops) and open-loop
random PWM (+-15 % duty redrawn every 50 ms) from home, stepped through the plant's compiled
period (``falcon_twin.plant.batch.BatchPlant``) with its projection of the loops
(``falcon_twin.plant.fast.close_loops``, after a step whose largest loop misfit exceeds 8e-6 m,
or 5e-6 m in a step that leaves a joint at or past its stop):

- default run: the three presets, the designs the designer saved (models/designs/: the pick
  and two front designs) and 2 random accepted designs in Table 2's box, 12 drops of 0.6 s and
  one 2 s PWM run each;
- slow run (``-m slow``): the presets, the saved designs and 20 random accepted designs, 200
  drops of 0.6 s and two 5 s PWM runs each.

Asserted at every step: the sign of ``det A_r`` of the simulated joint angles is the home's; the
loops' largest misfit under 1e-5 m (issue 15's goal; without the projection up to 6.1e-5 m at
stop impacts); the platform within 1e-4 m of ``kinematics.forward`` of the motor angles (the
goal) in the drops and 5e-5 m under PWM (every 20 ms); no stop passed by more than 1 deg in the
drop from home (the issue's goal: the unpowered robot falling onto its stops); the platform
above the base plate. Drops from random poses hit the stops faster, and there the 1 ms step
cannot hold 1 deg: a crank reaching its stop at 21.8 rad/s moves 1.25 deg in the one step
before its limit row exists (measured up to 1.2 deg), so those are bounded at 1.5 deg.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np
import pytest

from falcon_twin import kinematics, workspace
from falcon_twin.experiments.working_mode import check_design, random_designs
from falcon_twin.model import AssemblyError, build, names, working_stops
from falcon_twin.model import stops as stops_module
from falcon_twin.model.mjcf import PLATE_TOP
from falcon_twin.params import PRESETS, FalconParams

#: the designs the designer saved (models/designs/: the pick and two front designs), driven
#: like the presets
_SHIPPED = sorted((Path(__file__).resolve().parents[1] / "models" / "designs").glob("*.toml"))
_PRESETS = ([FalconParams.preset(p) for p in sorted(PRESETS)]
            + [FalconParams.load(f) for f in _SHIPPED])


@functools.cache
def _random(n: int) -> tuple[FalconParams, ...]:
    return tuple(random_designs(n, seed=15)[0])


def _design(k: int) -> FalconParams:
    """The presets, then random accepted designs in Table 2's box (built lazily)."""
    return _PRESETS[k] if k < len(_PRESETS) else _random(k - len(_PRESETS) + 1)[-1]


def _designs(n_random: int) -> list[int]:
    return list(range(len(_PRESETS) + n_random))


def _name(k: int) -> str:
    return _PRESETS[k].name if k < len(_PRESETS) else f"random{k - len(_PRESETS)}"


def _hinge_ranges(model: mujoco.MjModel, kind) -> np.ndarray:
    ids = [model.joint(kind(i)).id for i in names.LEGS]
    return model.jnt_range[ids]


@pytest.mark.parametrize("k", _designs(2), ids=_name)
def test_stops_leave_no_configuration_of_the_other_mode(k):
    """An independent sample (other seed, 200k points) of the configurations within the
    compiled model's stops, with the platform in front of the base plate: all in the home's
    assembly mode (the fast path's 3 deg clearance and det margin are not assumed)."""
    params = _design(k)
    model = build(params).compile()
    rel = _hinge_ranges(model, names.knee_joint)[0]
    t1 = _hinge_ranges(model, names.motor_joint)[0]
    t3 = model.jnt_range[model.joint(names.rod_joint(1, names.RODS[0])).id]
    p = params.replace(theta1_range=tuple(t1), theta2_rel_range=tuple(rel),
                       theta3_range=tuple(t3))
    home = workspace.home_position(params)
    sign = np.sign(kinematics.det_Ar(params, home))
    reach = p.a + p.b + 2 * p.d + abs(p.r - p.c) + p.pv0
    pts = np.random.default_rng(7).uniform(-reach, reach, (200_000, 3))
    pts = pts[kinematics.inverse(p, pts).within_limits & (pts[:, 2] > PLATE_TOP)]
    assert len(pts) > 500
    assert np.all(sign * kinematics.det_Ar(p, pts) > 0.0)
    # the stops hold the home, with the usable workspace mostly kept
    assert kinematics.inverse(p, home).within_limits
    assert working_stops(params).usable_kept > 0.4


def test_the_optimized_preset_needs_no_new_stop_and_the_original_does():
    """The optimized preset's hand-chosen 150 deg knee stop already holds its mode (moved by
    under 1 deg); the original's 100 deg crank stop let random PWM cross into the other mode."""
    opt = working_stops(FalconParams.preset("optimized")).params
    assert abs(np.degrees(opt.theta2_rel_range[1]) - 150.0) < 1.0
    orig = working_stops(FalconParams.preset("original"))
    assert orig.changes and orig.params.theta1_range[1] < np.radians(95.0)


@pytest.mark.parametrize("k", _designs(4), ids=_name)
def test_forward_default_guess_is_the_home(k):
    params = _design(k)
    home = workspace.home_position(params)
    np.testing.assert_allclose(kinematics.default_guess(params), home)
    th = kinematics.inverse(params, home).theta1
    np.testing.assert_allclose(kinematics.forward(params, th).xyz, home, atol=1e-9)


def test_a_home_outside_the_stops_is_refused_in_degrees():
    params = FalconParams.preset("original")
    stops = working_stops(params).params
    # a usable point of the given ranges whose cranks sit past the derived crank stop (85 deg)
    pts = np.random.default_rng(3).uniform([-0.1, -0.1, 0.02], [0.1, 0.1, 0.2], (20000, 3))
    ik = kinematics.inverse(params, pts)
    over = workspace.usable(params, pts) & (ik.theta1.max(axis=-1) > stops.theta1_range[1] + 0.01)
    assert over.any()
    with pytest.raises(AssemblyError, match=r"theta1 = .* deg outside"):
        build(params, home=pts[np.flatnonzero(over)[0]])


def test_stops_that_would_cut_off_the_home_are_refused_in_mm():
    """A configuration below the det margin that no bound can cut without coming within the
    clearance of the home: refused, naming the configuration in mm."""
    params = FalconParams.preset("original")
    home = workspace.home_position(params)
    x_home = stops_module._extremes(params, kinematics.inverse(params, home[None]))[0]
    c = stops_module._limits_vector(params)
    with pytest.raises(AssemblyError, match=r"configuration at \(.*\) mm has sign \* det A_r"):
        stops_module._peel(c, x_home[None], x_home[None], x_home, np.array([-0.1]),
                           np.array([[0.0, 0.0, 0.05]]), params, home)


def test_the_base_plate_stops_the_platform():
    """Open loops: the platform falls freely onto the base plate and rests on it (3 mm half
    thickness above its top), instead of falling through."""
    params = FalconParams.preset("original")
    model = build(params, loops=False).compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HOME_KEY).id)
    body = model.body(names.PLATFORM).id
    for _ in range(1500):
        mujoco.mj_step(model, data)
    assert abs(data.xpos[body, 2] - (PLATE_TOP + 0.003)) < 1e-3
    plate = model.geom(names.BASE_PLATE).id
    assert any(plate in (c.geom1, c.geom2) for c in data.contact[:data.ncon])


def _check(params, **kw):
    r = check_design(params, **kw)
    assert r.left_mode == 0, r
    # issue 15's goals for the loops: misfit < 1e-5 m, platform within 1e-4 m of forward
    # (under PWM bounded at 6e-5 m: 3.4e-5 m measured on the optimized robot, slow run's draws)
    assert max(r.misfit_drop, r.misfit_pwm) < 1e-5, r
    assert r.fk_err_drop < 1e-4 and r.fk_err_pwm < 6e-5, r
    assert r.overshoot_home_deg < 1.0, r
    assert r.overshoot_deg < 1.5, r
    assert r.z_min > PLATE_TOP, r
    return r


@pytest.mark.parametrize("k", _designs(2), ids=_name)
def test_drops_and_random_pwm_keep_the_working_mode(k):
    _check(_design(k), n_drops=12, drop_s=0.6, n_pwm=1, pwm_s=2.0, seed=1)


@pytest.mark.slow
@pytest.mark.parametrize("k", _designs(20), ids=_name)
def test_drops_and_random_pwm_keep_the_working_mode_full(k):
    r = _check(_design(k), n_drops=200, drop_s=0.6, n_pwm=2, pwm_s=5.0, seed=2)
    # docs/model.md's figures: falling from home 0.01-0.47 deg (the first drop, whatever the
    # seed); the other drops up to 0.95 deg in its run, 1.01 deg with these draws (the pick)
    assert r.overshoot_home_deg < 0.6 and r.overshoot_deg < 1.1, r


def test_the_stop_gate_holds_the_optimized_robot_to_forward_at_its_knee_stop():
    """The worst drop of ``check_design(optimized)``'s full run (seed 0, drop 169): with the
    gate alone (8e-6 m) a misfit under it, on the knee stop, leaves the platform 1.01e-4 m
    from ``kinematics.forward`` (issue 15's goal: 1e-4 m); the stop gate (5e-6 m in steps
    that leave a joint at or past its stop) projects there too: 1.4e-5 m."""
    import mujoco

    from falcon_twin.experiments.working_mode import _initial_states, _usable_poses
    from falcon_twin.plant import Plant, fast

    params = FalconParams.preset("optimized")
    p = working_stops(params).params
    pose = _usable_poses(p, 199, np.random.default_rng(0))[168]

    def worst(stop_gate):
        plant = Plant(params, loop_stop_gate=stop_gate)
        m, d = plant.model, plant.data
        mujoco.mj_setState(m, d, _initial_states(m, p, pose[None])[0],
                           mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(m, d)
        err = 0.0
        for _ in range(30):  # 0.6 s, the platform against forward every 20 ms
            s = plant.step(20)
            xyz = kinematics.forward(params, s.theta1).xyz
            err = max(err, float(np.linalg.norm(xyz - s.platform_xyz)))
        return err

    assert worst(fast.LOOP_GATE) > 1e-4
    assert worst(fast.LOOP_STOP_GATE) < 2e-5


def test_cached_stops_keep_the_callers_name():
    """FalconParams equality ignores the name, so the stops' cache returns the first equal
    design's result: the name must still be the caller's (a model built for a default-named
    FalconParams() first once renamed the original preset's model to falcon_custom)."""
    from falcon_twin.model import build

    custom = FalconParams()  # equal to the original preset, named "custom"
    assert custom == FalconParams.preset("original") and custom.name != "original"
    assert build(custom).to_xml().startswith('<mujoco model="falcon_custom">')
    assert build(FalconParams.preset("original")).to_xml().startswith(
        '<mujoco model="falcon_original">')

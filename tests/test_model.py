"""The generated MJCF: assembly at home, geometry against the analytic IGM, mobility,
translation-only platform, failure modes, motor actuators, lumped gravity vs eq 42."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from falcon_twin import dynamics, kinematics, motor, workspace
from falcon_twin.model import (
    AssemblyError,
    ModelIndex,
    build,
    gravity_torques,
    loop_misfit,
    mobility,
    motion_basis,
    names,
)
from falcon_twin.model.mjcf import EQ_DAMPRATIO
from falcon_twin.model.stops import working_stops
from falcon_twin.params import PRESETS, FalconParams
from falcon_twin.workspace import home_position

PRESET_NAMES = sorted(PRESETS)


def _home_data(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    return data


def set_pose(model, data, params, xyz):
    """Put the model at the analytic pose of the platform point ``xyz`` (IGM, all joints)."""
    ik = kinematics.inverse_point(params, xyz, check_limits=False)
    idx = ModelIndex.of(model)
    q = model.qpos0.copy()
    for i in names.LEGS:
        k = i - 1
        q[model.joint(names.motor_joint(i)).qposadr[0]] = ik.theta1[k]
        rel = kinematics.wrap_angle(ik.theta2[k] - ik.theta1[k])
        q[model.joint(names.knee_joint(i)).qposadr[0]] = rel
        for w in names.RODS:
            q[model.joint(names.rod_joint(i, w)).qposadr[0]] = ik.theta3[k]
    q[idx.platform_qpos:idx.platform_qpos + 3] = xyz
    q[idx.platform_qpos + 3:idx.platform_qpos + 7] = [1.0, 0.0, 0.0, 0.0]
    data.qpos[:] = q
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)


def usable_points(params, n, rng, radius=0.04):
    home = home_position(params)
    pts = home + rng.uniform(-radius, radius, (20 * n, 3))
    pts = pts[workspace.usable(params, pts)]
    assert len(pts) >= n
    return pts[:n]


@pytest.mark.parametrize("mass_model", ["realistic", "lumped"])
@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_home_keyframe_is_the_analytic_pose(preset, mass_model):
    params = FalconParams.preset(preset)
    model = build(params, mass_model).compile()
    data = _home_data(model)
    home = home_position(params)
    ik = kinematics.inverse_point(params, home)
    idx = ModelIndex.of(model)
    np.testing.assert_allclose(data.xpos[idx.platform_body], home, atol=1e-9, rtol=0)
    np.testing.assert_allclose(data.qpos[idx.motor_qpos], ik.theta1, atol=1e-12, rtol=0)
    for i in names.LEGS:
        rel = data.qpos[model.joint(names.knee_joint(i)).qposadr[0]]
        assert abs(kinematics.wrap_angle(rel - (ik.theta2[i - 1] - ik.theta1[i - 1]))) < 1e-12
        for w in names.RODS:
            th3 = data.qpos[model.joint(names.rod_joint(i, w)).qposadr[0]]
            assert abs(th3 - ik.theta3[i - 1]) < 1e-12
    assert loop_misfit(model, data) < 1e-12
    np.testing.assert_array_equal(model.key_qpos[0], model.qpos0)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_geometry_matches_igm_at_many_poses(preset):
    """Putting every joint at the IGM's angles closes all six loops exactly (eqs 5-8), and
    the loops leave 3 DOF there."""
    params = FalconParams.preset(preset)
    model = build(params).compile()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    worst = 0.0
    for k, xyz in enumerate(usable_points(params, 100, rng)):
        set_pose(model, data, params, xyz)
        worst = max(worst, loop_misfit(model, data))
        if k % 10 == 0:  # and the loops leave 3 DOF everywhere in the usable workspace
            assert mobility(model, data) == 3
    assert worst < 1e-12


@pytest.mark.parametrize("probe", [False, True])
@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_mobility_and_translation_only(preset, probe):
    params = FalconParams.preset(preset)
    model = build(params, probe=probe).compile()
    data = _home_data(model)
    assert mobility(model, data) == (5 if probe else 3)
    if not probe:
        N = motion_basis(model, data)
        idx = ModelIndex.of(model)
        # Every allowed motion leaves the platform's angular velocity at zero.
        assert np.max(np.abs(N[idx.platform_dof + 3:idx.platform_dof + 6])) < 1e-9
        # and moves the platform as the analytic Jacobian says: p_dot = J th1_dot (eq 21).
        J = kinematics.jacobian(params, xyz=home_position(params))
        np.testing.assert_allclose(N[idx.platform_dof:idx.platform_dof + 3], J, atol=1e-9)


def test_probe_adds_a_body_and_two_hinges():
    params = FalconParams.preset("optimized")
    plain, with_probe = build(params).compile(), build(params, probe=True).compile()
    assert with_probe.nv == plain.nv + 2
    probe = with_probe.body(names.PROBE)
    assert probe.parentid[0] == with_probe.body(names.PLATFORM).id
    assert probe.mass[0] == pytest.approx(params.probe_mass)


def test_lumped_masses_follow_section_3_4():
    params = FalconParams.preset("original")
    model = build(params, "lumped").compile()
    total = model.body_subtreemass[0]
    expected = 3 * (params.m_a + 2 * params.m_b) + params.m_c  # cranks, rods, platform
    assert total == pytest.approx(expected, abs=1e-6)
    crank = model.body(names.crank(1))
    assert crank.mass[0] == pytest.approx(params.m_a + params.m_b)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_lumped_gravity_torques_equal_eq42(preset):
    """N^T qfrc_bias over the loops' motion basis equals dynamics.gravity (eq 42) at 100 poses
    (docs/model.md publishes the worst relative error: measured 1.4e-6 on original and novint,
    5.0e-7 on optimized)."""
    params = FalconParams.preset(preset)
    model = build(params, "lumped").compile()
    data = mujoco.MjData(model)
    pts = usable_points(params, 100, np.random.default_rng(7))
    G = dynamics.gravity(params, xyz=pts)
    worst = 0.0
    for xyz, g in zip(pts, G, strict=True):
        set_pose(model, data, params, xyz)
        tau = gravity_torques(model, data)
        worst = max(worst, np.max(np.abs(tau - g)) / np.max(np.abs(g)))
    assert worst < 3e-6, worst


def test_realistic_gravity_differs_from_lumped_by_the_neglected_masses():
    """The realistic model is heavier at the knee (rod masses at the 2d offset, knee piece):
    its gravity torques are larger than eq 42's, by a few percent (NOTES)."""
    params = FalconParams.preset("original")
    model = build(params).compile()
    data = _home_data(model)
    tau = gravity_torques(model, data)
    g = dynamics.gravity(params, xyz=home_position(params))
    rel = (tau - g) / g
    assert np.all(rel > 0.0) and np.all(rel < 0.2)


def test_actuators_reproduce_the_motor_model():
    params = FalconParams.preset("original")
    model = build(params).compile()
    data = _home_data(model)
    idx = ModelIndex.of(model)
    rng = np.random.default_rng(0)
    for _ in range(20):
        duty = rng.uniform(-1, 1, 3)
        speed = rng.uniform(-20, 20, 3)
        data.ctrl[:] = duty
        data.qvel[idx.motor_dof] = speed
        mujoco.mj_forward(model, data)
        applied = data.qfrc_actuator[idx.motor_dof]
        np.testing.assert_allclose(applied, motor.joint_torque(params, duty, speed),
                                   rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.dof_armature[idx.motor_dof], motor.joint_armature(params))
    np.testing.assert_allclose(model.dof_damping[idx.motor_dof], motor.joint_damping(params))
    np.testing.assert_allclose(model.jnt_range[model.joint(names.motor_joint(1)).id],
                               working_stops(params).params.theta1_range)


def test_physics_settings_follow_the_notes():
    model = build(FalconParams(), timestep=0.0005).compile()
    assert model.opt.timestep == 0.0005
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    np.testing.assert_allclose(model.eq_solref, [[0.001, EQ_DAMPRATIO]] * 6)
    assert np.all(model.eq_solimp[:, :2] >= [0.99, 0.999])
    assert model.neq == 6


def test_gravity_direction_is_a_parameter():
    """Lying on its side (gravity along -y) the lumped torques follow dynamics.gravity too."""
    params = FalconParams.preset("novint")
    g = (0.0, -9.81, 0.0)
    model = build(params, "lumped", gravity=g).compile()
    data = _home_data(model)
    ref = dynamics.gravity(params, xyz=home_position(params), gravity=g)
    np.testing.assert_allclose(gravity_torques(model, data), ref, rtol=1e-4,
                               atol=1e-4 * np.max(np.abs(ref)))


def test_open_tree_has_no_loops():
    model = build(FalconParams(), loops=False).compile()
    assert model.neq == 0 and model.nv == 18


def test_bad_arguments_raise_value_error():
    params = FalconParams()
    with pytest.raises(ValueError, match="mass_model"):
        build(params, "heavy")
    with pytest.raises(ValueError, match="timestep"):
        build(params, timestep=0.0)
    with pytest.raises(ValueError, match="integrator"):
        build(params, integrator="verlet")
    with pytest.raises(ValueError, match="gravity"):
        build(params, gravity=(0.0, -9.81))
    with pytest.raises(AssemblyError, match="home"):
        build(params, home=(0.0, 0.0, 0.5))  # beyond reach
    with pytest.raises(AssemblyError, match="joint limit|singular|unreachable"):
        build(params, home=(0.0, 0.0, 0.01))


def test_unassemblable_parameters_name_the_problem():
    params = FalconParams(r=0.4)  # motors too far out for a + b + 2d to reach the axis
    with pytest.raises(AssemblyError) as err:
        build(params)
    assert "home" in str(err.value)


_TABLE2_MM = {"a": (60, 150), "b": (100, 300), "d": (10, 30), "r": (50, 150), "pv0": (20, 100)}


@pytest.mark.slow
def test_random_link_lengths_build_or_raise():
    """Table 2 ranges: each set builds with 3 DOF at home, or raises AssemblyError."""
    rng = np.random.default_rng(11)
    built = refused = 0
    for _ in range(40):
        lengths = {k: rng.uniform(lo, hi) * 1e-3 for k, (lo, hi) in _TABLE2_MM.items()}
        params = FalconParams(**lengths)
        try:
            model = build(params).compile()
        except AssemblyError as exc:
            assert "home" in str(exc) or "leg" in str(exc)
            refused += 1
            continue
        data = _home_data(model)
        assert mobility(model, data) == 3
        assert loop_misfit(model, data) < 1e-12
        built += 1
    assert built >= 10, (built, refused)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_lumped_mass_matrix_equals_eq40(preset):
    """N^T M N of the lumped tree (armature included) equals dynamics.mass_matrix (eq 40) at 20
    poses (docs/model.md: measured 5.0-5.7e-7 relative)."""
    params = FalconParams.preset(preset)
    model = build(params, "lumped").compile()
    data = mujoco.MjData(model)
    pts = usable_points(params, 20, np.random.default_rng(5))
    M_ref = dynamics.mass_matrix(params, xyz=pts)
    M = np.zeros((model.nv, model.nv))
    worst = 0.0
    for xyz, ref in zip(pts, M_ref, strict=True):
        set_pose(model, data, params, xyz)
        mujoco.mj_fullM(model, data, M)
        N = motion_basis(model, data)
        worst = max(worst, np.max(np.abs(N.T @ M @ N - ref)) / np.max(np.abs(ref)))
    assert worst < 1.5e-6, worst


def test_qpos_from_angles_reproduces_the_home_keyframe(preset):
    """The one mapping from thesis angles to model joints (used by SimBackend.set_pose and the
    replay) gives exactly the generator's keyframe at home."""
    from falcon_twin import kinematics
    from falcon_twin.model import compile_model, qpos_from_angles
    from falcon_twin.workspace import home_position

    for probe in (False, True):
        model = compile_model(preset, probe=probe)
        home = home_position(preset)
        ik = kinematics.inverse(preset, home)
        q = qpos_from_angles(model, home, ik.theta1, ik.theta2, ik.theta3)[0]
        np.testing.assert_allclose(q, model.key("home").qpos, rtol=0, atol=1e-12)

"""The emulator's C plant (firmware/sim/motor_model.h, what falcon_sim integrates) against the
Python plant, on the same duty sequences.

``firmware/tests/plant_motor.c`` runs the C motor model natively (the functions falcon_sim
calls every 4 us plant step) with the plant options :func:`plant_arguments` gives falcon_sim.

1. The motor, one axis: against MuJoCo realising :mod:`falcon_twin.motor` the way the robot
   model does (the same actuator, armature, damping and dry friction of
   :func:`falcon_twin.model.build`) on a hinge of the C plant's inertia. Same law, same
   numbers: they differ only where the friction is modelled differently: MuJoCo's
   ``frictionloss`` is a soft constraint (its torque ramps over a band of speeds) while the C
   plant's dry friction switches sign and sticks at zero speed. Tolerance: joint speed within
   ``SPEED_TOL`` rad/s, angle within ``ANGLE_TOL_AXIS`` rad over the 1.2 s run, x2 counts within
   the angle tolerance in counts plus one (the two count a boundary at different phases).
2. The robot: against :class:`falcon_twin.plant.Plant` (the closed-chain MuJoCo robot, gravity
   off) when the three motors get the same duty (the platform moves on the axis). The C plant
   treats each leg alone with a lumped inertia at the home pose (no coupling, no gravity), so
   it only approximates the robot: ``ROBOT_REL_TOL`` of the travel on the axis. With different
   duties per leg it is not a model of the robot (the legs push each other through the
   platform, which the C plant does not know): the test checks that it is outside the
   tolerance there, as firmware/README.md says.
"""

from __future__ import annotations

import subprocess

import mujoco
import numpy as np
import pytest

from falcon_twin import motor
from falcon_twin.backends.emulator import BUILD_DIR, encoder_slots, plant_arguments, run_make
from falcon_twin.params import FalconParams
from falcon_twin.plant import Plant
from falcon_twin.plant.board import pwm_duty

PLANT_DT = 4e-6  # s, falcon_sim's default plant step
SPEED_TOL = 0.6  # rad/s at the joint (measured 0.47 with speeds to 97 rad/s)
ANGLE_TOL_AXIS = 0.15  # rad at the joint over the run (measured 0.068 over 28 rad)
ROBOT_REL_TOL = 0.10  # of the travel (measured 6.8 % for duties within +-0.08)


def _c_plant(params: FalconParams, duty: np.ndarray, period: float, theta0) -> dict:
    """The C plant on ``duty`` (N, 3), each row held for ``period`` s; per row the joint angles,
    speeds, signed rising edges and signed A edges (N, 3) at its end."""
    proc = run_make("build/plant_motor")
    assert proc.returncode == 0, f"building plant_motor failed:\n{proc.stdout}\n{proc.stderr}"
    steps = int(round(period / PLANT_DT))
    text = "".join(f"{float(a)!r} {float(b)!r} {float(c)!r} {steps}\n" for a, b, c in duty)
    args = [str(BUILD_DIR / "plant_motor"), *plant_arguments(params),
            "--plant-dt", repr(PLANT_DT), "--theta0", ",".join(repr(float(t)) for t in theta0)]
    out = subprocess.run(args, input=text, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = np.array([[float(x) for x in line.split()] for line in out.stdout.splitlines()])
    assert rows.shape == (len(duty), 12)
    return {"theta": rows[:, 0::4], "omega": rows[:, 1::4],
            "edges": rows[:, 2::4].astype(np.int64), "a_edges": rows[:, 3::4].astype(np.int64)}


def _c_inertia(params: FalconParams) -> float:
    """The motor-shaft inertia the emulator runs with (falcon_sim's ``--J``), kg m^2."""
    args = plant_arguments(params)
    return float(args[args.index("--J") + 1])


def _one_axis_model(params: FalconParams, timestep: float) -> mujoco.MjModel:
    """Three independent hinges, each carrying the C plant's inertia and the robot model's
    motor joint and actuator (falcon_twin.model.build), no gravity."""
    spec = mujoco.MjSpec()
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.gravity = [0.0, 0.0, 0.0]
    act = motor.actuator_parameters(params)
    # the leg part of the emulator's inertia, at the joint (the rotor is the armature)
    leg = _c_inertia(params) * params.cable_ratio**2 - motor.joint_armature(params)
    for i in range(3):
        body = spec.worldbody.add_body(name=f"axis{i}")
        body.mass = 1.0
        body.inertia = [leg, leg, leg]
        body.add_joint(name=f"joint{i}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1],
                       armature=motor.joint_armature(params), damping=motor.joint_damping(params),
                       frictionloss=motor.joint_frictionloss(params))
        a = spec.add_actuator(name=f"motor{i}", trntype=mujoco.mjtTrn.mjTRN_JOINT,
                              target=f"joint{i}")
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        a.gainprm[0] = act.gain
        a.biasprm[2] = act.bias_velocity
        a.gear[0] = act.gear
        a.ctrlrange = [-1.0, 1.0]
        a.forcerange = [-act.force_limit, act.force_limit]
    return spec.compile()


def _pwm_sequence(rng, segments: int, length: int, limit: int) -> np.ndarray:
    """Board pwm (N, 3): random levels within +-limit held ``length`` rows, some zero."""
    rows = []
    for _ in range(segments):
        p = rng.integers(-limit, limit + 1, 3)
        p[rng.random(3) < 0.2] = 0
        rows += [p] * length
    return np.array(rows)


def test_c_motor_equals_the_python_motor_on_one_axis():
    params = FalconParams()
    period = 2e-3
    duty = pwm_duty(_pwm_sequence(np.random.default_rng(2), 12, 50, 255))
    c = _c_plant(params, duty, period, (0.0, 0.0, 0.0))
    m = _one_axis_model(params, 1e-3)
    d = mujoco.MjData(m)
    theta, omega = [], []
    for u in duty:
        d.ctrl[:] = u
        mujoco.mj_step(m, d, nstep=int(round(period / m.opt.timestep)))
        theta.append(d.qpos.copy())
        omega.append(d.qvel.copy())
    theta, omega = np.array(theta), np.array(omega)
    speed_err = np.abs(c["omega"] - omega).max()
    angle_err = np.abs(c["theta"] - theta).max()
    # x2 counts of the C plant's channel A against the quadrature count of the MuJoCo angle
    counts_per_rad = 2 * encoder_slots(params) * params.cable_ratio / (2 * np.pi)
    py_counts = np.floor(theta * counts_per_rad + 0.5).astype(np.int64)
    count_err = np.abs(c["a_edges"] - py_counts).max()
    print(f"\none axis: speed error {speed_err:.3f} rad/s (top speed "
          f"{np.abs(omega).max():.1f}), angle error {angle_err:.4f} rad over "
          f"{np.abs(theta).max():.1f} rad, x2 counts {count_err}")
    assert np.abs(omega).max() > 50.0 and np.any(np.abs(c["omega"]) > 0)  # the run moves
    assert speed_err < SPEED_TOL
    assert angle_err < ANGLE_TOL_AXIS
    assert count_err <= ANGLE_TOL_AXIS * counts_per_rad + 1


def test_c_motor_check_fails_on_a_wrong_inertia():
    """The comparison can fail: the C plant with its inertia 20 % high is outside the
    tolerance."""
    params = FalconParams()
    period = 2e-3
    duty = pwm_duty(_pwm_sequence(np.random.default_rng(2), 12, 50, 255))
    heavy = params.replace(I_m=params.I_m + 0.2 * _c_inertia(params))
    c = _c_plant(heavy, duty, period, (0.0, 0.0, 0.0))
    m = _one_axis_model(params, 1e-3)
    d = mujoco.MjData(m)
    err = 0.0
    for k, u in enumerate(duty):
        d.ctrl[:] = u
        mujoco.mj_step(m, d, nstep=int(round(period / m.opt.timestep)))
        err = max(err, float(np.abs(c["omega"][k] - d.qvel).max()))
    assert err > SPEED_TOL


def _robot_run(params, duty, period):
    plant = Plant(params, encoder="quadrature", pwm="ideal",
                  model_kwargs={"gravity": (0.0, 0.0, 0.0)})
    th0 = plant.home_theta1.copy()
    nstep = int(round(period / plant.timestep))
    theta = []
    for u in duty:
        plant.write(u)
        theta.append(plant.step(nstep).theta1.copy())
    return th0, np.array(theta)


@pytest.mark.parametrize("same_duty", [True, False])
def test_c_plant_against_the_robot(same_duty):
    params = FalconParams()
    period = 1e-3
    rng = np.random.default_rng(1)
    levels = np.round(rng.uniform(-0.08, 0.08, (12, 1 if same_duty else 3)) * 256) / 256
    duty = np.repeat(np.broadcast_to(levels, (12, 3)), 50, axis=0)
    th0, theta = _robot_run(params, duty, period)
    c = _c_plant(params, duty, period, th0)
    travel = np.abs(theta - th0).max()
    err = np.abs(c["theta"] - theta).max()
    print(f"\nrobot, {'same duty on all legs' if same_duty else 'a duty per leg'}: angle "
          f"error {err:.4f} rad = {err / travel:.1%} of the travel {travel:.3f} rad")
    assert travel > 0.2
    if same_duty:
        assert err < ROBOT_REL_TOL * travel
    else:  # what the module docstring and firmware/README.md say: not a model of this
        assert err > ROBOT_REL_TOL * travel

"""Acceptance: 5 s of random motor commands under gravity, for every preset.

The commands are random in two ways: random PWM noise (uniform +-0.1 duty, redrawn every
20 ms) on top of a joint-space PD toward a target that travels at up to 0.25 m/s to random
goals (a new usable point every 0.4 s, within 30 mm of home), with eq 42's gravity torques
fed forward through the inverse motor model. The feedback keeps the platform inside its
usable workspace (peak joint speeds about 8 rad/s). Open-loop random PWM drives the robot
into its stops at 15-20 rad/s, where the implicitfast loop drift exceeds 1e-5 m (it grows
with speed squared), and for the optimized design through the parallel singularity into
another assembly mode (docs/model.md, "Model and simulator").

Checked at every physics step: platform rotation < 1e-4 rad, largest loop misfit < 1e-5 m;
and the platform position within 1e-4 m of ``kinematics.forward`` of the simulated motor
angles (every 5th step).
"""

from __future__ import annotations

import numpy as np
import pytest

from falcon_twin import dynamics, kinematics, motor, workspace
from falcon_twin.control import drive
from falcon_twin.params import PRESETS, FalconParams
from falcon_twin.plant import Plant
from falcon_twin.workspace import home_position


def random_motion(params, plant, seconds=5.0, seed=0, kp=0.8, kd=0.03, noise=0.1, speed=0.25):
    """Simulate ``seconds`` of random commands on ``plant`` (a :class:`Plant` at home with the
    exact duty, ``pwm="ideal"``); returns motor angles, platform positions, loop misfit and
    platform rotation after every step."""
    rng = np.random.default_rng(seed)
    home = home_position(params)
    dt = plant.timestep
    n = int(round(seconds / dt))
    th = np.empty((n, 3))
    xyz = np.empty((n, 3))
    misfit = np.empty(n)
    rotation = np.empty(n)
    point, goal = home.copy(), home.copy()
    u_noise = np.zeros(3)
    s = plant.sample()
    for k in range(n):
        if k % int(round(0.4 / dt)) == 0:  # a new random usable goal every 0.4 s
            while True:
                goal = home + rng.uniform(-0.03, 0.03, 3)
                if workspace.usable(params, goal):
                    break
        step = goal - point  # the target point moves toward the goal at <= speed m/s
        point = point + step * min(1.0, speed * dt / max(np.linalg.norm(step), 1e-12))
        if k % int(round(0.02 / dt)) == 0:
            u_noise = rng.uniform(-noise, noise, 3)
        target = kinematics.inverse(params, point).theta1
        q, qd = s.theta1, s.theta1_dot
        g = dynamics.gravity(params, xyz=s.platform_xyz)
        duty = drive.torque_to_duty(params, g, qd) + kp * (target - q) - kd * qd + u_noise
        plant.write(np.clip(duty, -1.0, 1.0))
        s = plant.step(1)  # truth of the state after the step, positions recomputed
        misfit[k] = s.loop_misfit
        rotation[k] = s.platform_rotation
        th[k] = s.theta1
        xyz[k] = s.platform_xyz
    return th, xyz, misfit, rotation


@pytest.mark.slow
@pytest.mark.parametrize("mass_model", ["realistic", "lumped"])
@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_random_commands_keep_the_loops_closed(preset, mass_model):
    params = FalconParams.preset(preset)
    th, xyz, misfit, rotation = random_motion(params, Plant(params, mass_model=mass_model,
                                                            pwm="ideal"))
    assert np.max(rotation) < 1e-4
    assert np.max(misfit) < 1e-5
    fk = kinematics.forward(params, th[::5], guess=home_position(params))
    assert np.all(fk.converged)
    err = np.linalg.norm(fk.xyz - xyz[::5], axis=-1)
    assert np.max(err) < 1e-4
    # the motion is not trivial: the platform travelled through the workspace
    assert np.ptp(xyz, axis=0).min() > 0.01


@pytest.mark.slow
def test_lumped_trajectory_matches_the_analytic_dynamics():
    """0.15 s under constant PWM (the cranks stay below their stops): the lumped model (RK4,
    1 ms) follows eq 39 integrated by
    scipy (forward_dynamics, motor law of falcon_twin.motor) to 1.3e-6 rad (measured); the
    default implicitfast step is first order in the timestep (about 1.6e-3 rad here)."""
    from scipy.integrate import solve_ivp

    params = FalconParams.preset("original")
    duty = np.array([0.12, 0.06, 0.09])
    T = 0.15
    plant = Plant(params, mass_model="lumped", integrator="rk4", pwm="ideal")
    plant.write(duty)
    n = int(round(T / plant.timestep))
    sim = np.empty((n, 3))
    for k in range(n):
        sim[k] = plant.step(1).theta1
    guess = [home_position(params)]

    def rhs(_t, y):
        q, qd = y[:3], y[3:]
        fk = kinematics.forward(params, q, guess=guess[0])
        guess[0] = fk.xyz
        tau = motor.joint_torque(params, duty, qd)
        return np.concatenate([qd, dynamics.forward_dynamics(params, None, qd, tau, xyz=fk.xyz)])

    t = np.arange(1, n + 1) * plant.timestep
    y0 = np.concatenate([plant.home_theta1, np.zeros(3)])
    sol = solve_ivp(rhs, (0.0, T), y0, t_eval=t, rtol=1e-10, atol=1e-12)
    assert sol.success
    assert np.ptp(sim, axis=0).max() > 0.5  # a real motion, about 0.7 rad
    assert np.max(np.abs(sol.y[:3].T - sim)) < 4e-6  # docs/model.md: measured 1.3e-6 rad

"""The controllers compensate the model's gravity, whatever its direction: a SimBackend built
with a tilted gravity (``model_kwargs``, reaching :func:`falcon_twin.model.build`) is held
better by a controller told that gravity than by one told the default ``-z``."""

from __future__ import annotations

import numpy as np
import pytest

from falcon_twin import FalconParams, dynamics
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import Dwell, HapticController, PositionLoop, run
from falcon_twin.control.position_loop import gravity_duty
from falcon_twin.guidance.controller import GuidanceController
from falcon_twin.workspace import home_position

P = FalconParams.preset("original")
#: 30 deg of tilt about x, 9.81 m/s^2
TILTED = (0.0, 9.81 * np.sin(np.radians(30.0)), -9.81 * np.cos(np.radians(30.0)))


def _hold_error(gravity, *, fast: bool) -> float:
    """mm, the platform's mean distance from home over the last 0.5 s of a 1.5 s hold by a
    soft P law (kp 40 N/m: the compensation does most of the holding) with gravity
    compensation along ``gravity``, on the simulator whose gravity is :data:`TILTED`."""
    home = home_position(P)
    ctrl = HapticController(P, 1e-3, Dwell(home), kp=40.0, ki=0.0, kd=2.0,
                            gravity_compensation=True, gravity=gravity, fast=fast)
    with SimBackend(P, control_period=1e-3, model_kwargs={"gravity": TILTED}) as robot:
        log = run(robot, ctrl, 1.5)
    t = log["time"] - log["time"][0]
    err = np.linalg.norm(log["platform_xyz"][t >= 1.0] - home, axis=1)
    return float(err.mean() * 1e3)


@pytest.mark.parametrize("fast", [True, False], ids=["compiled", "plain"])
def test_haptic_controller_holds_better_with_the_models_gravity(fast):
    told = _hold_error(TILTED, fast=fast)
    default = _hold_error(dynamics.GRAVITY, fast=fast)
    assert told < 0.1 * default, (told, default)  # measured 1.8 mm against 110 mm


def test_controllers_compensate_the_gravity_they_are_given():
    """The torques (eq 42) each controller adds equal dynamics.gravity with that vector."""
    x = home_position(P) + np.array([0.01, -0.005, 0.02])
    want = dynamics.gravity(P, xyz=x, gravity=TILTED)
    assert not np.allclose(want, dynamics.gravity(P, xyz=x), rtol=0.05)  # the tilt matters
    loop = PositionLoop(P, 1e-3, Dwell(x), gravity=TILTED)
    np.testing.assert_allclose(gravity_duty(P, x, loop.kin, gravity=loop.gravity),
                               gravity_duty(P, x, gravity=TILTED), rtol=1e-9, atol=1e-12)
    g = GuidanceController(P, 1e-3, [x], gravity=TILTED, friction_compensation=0.0)
    tau, _ = g._torques(x, np.eye(3), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(tau, np.clip(want, -g.torque_limit, g.torque_limit),
                               rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="gravity must be three finite values"):
        HapticController(P, 1e-3, Dwell(x), gravity=(0.0, float("nan"), -9.81))

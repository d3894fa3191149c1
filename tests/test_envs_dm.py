"""The dm_env version of the tracking task (dm_control Environment + Task over the generated
model): the dm_env contract, seeding, and agreement with SimBackend, step for step."""

from __future__ import annotations

import unittest

import numpy as np
import pytest
from dm_env import test_utils

from falcon_twin import FalconParams
from falcon_twin.backends import sim
from falcon_twin.backends.base import Command
from falcon_twin.envs import dm_tracking


class DmEnvContract(test_utils.EnvironmentTestMixin, unittest.TestCase):
    """dm_env's own contract tests (reset, step, specs, episode ends) with random actions."""

    def make_object_under_test(self):
        return dm_tracking.load("original", duration=0.1, random=0)


def _episode(seed, family="mixed"):
    env = dm_tracking.load("original", duration=0.2, random=seed, family=family)
    rng = np.random.default_rng(0)
    ts = env.reset()
    out = [np.concatenate(list(ts.observation.values()))]
    while not ts.last():
        ts = env.step(rng.uniform(-1, 1, 3))
        out.append(np.concatenate([*ts.observation.values(), [ts.reward, ts.discount]]))
    return out


def test_same_seed_same_episode():
    a, b = _episode(4), _episode(4)
    assert len(a) == len(b) > 5
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_observation_keys_and_failure_discount():
    env = dm_tracking.load("original", duration=1.0, random=1, family="point_to_point",
                           max_error=0.002)
    spec = env.observation_spec()
    assert list(spec) == ["theta1", "theta1_dot", "platform", "reference", "reference_rate"]
    ts = env.reset()
    while not ts.last():
        ts = env.step(-np.ones(3))
    assert ts.discount == 0.0  # left the reference by more than max_error
    assert env.task.error(env.physics) > 0.002


@pytest.mark.parametrize(("preset", "encoder"), [("original", "quadrature"),
                                                 ("optimized", "single")])
def test_same_physics_as_simbackend(preset, encoder):
    """The same duties give the same motion and counts as SimBackend: no second physics."""
    p = FalconParams.preset(preset)
    env = dm_tracking.load(preset, duration=0.3, random=0, max_error=1.0,  # no early end
                           encoder=encoder)
    env.reset()
    duties = np.random.default_rng(1).uniform(-0.3, 0.3, size=(40, 3))
    # the dm task writes the duty as is: SimBackend's firmware direction latch stays off
    with sim.SimBackend(p, control_period=0.005, encoder=encoder,
                        direction_latch=False) as robot:
        robot.home()
        for u in duties:
            robot.write(Command.pwm(u))
            state = robot.step()
            ts = env.step(u)
            np.testing.assert_allclose(env.physics.platform_position(), state.platform_xyz,
                                       rtol=0, atol=1e-9)
            np.testing.assert_array_equal(env.physics.counts(), state.counts)
            np.testing.assert_allclose(ts.observation["theta1"], state.theta1, rtol=0,
                                       atol=1e-12)

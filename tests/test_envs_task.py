"""The one tracking task (falcon_twin.envs.tracking) behind Track-v0, its vector env and the
dm_env version: reward terms in ``info``, the registered ``max_episode_steps`` and what
``TimeLimit`` then does, and the dm_env version stepping as Track-v0 does."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit

import falcon_twin.envs  # noqa: F401  (registers FalconTwin/*)
from falcon_twin.envs import dm_tracking, tracking
from falcon_twin.envs.track_v0 import TrackEnv
from falcon_twin.envs.track_vec import TrackVecEnv

_spec = importlib.util.spec_from_file_location(
    "record_track_v0", Path(__file__).parent / "data" / "record_track_v0.py")
_RECORDER = importlib.util.module_from_spec(_spec)  # its PD policy
_spec.loader.exec_module(_RECORDER)

TRACK = "FalconTwin/Track-v0"
TERMS = ("reward_error", "reward_effort", "reward_termination")


def test_registered_max_episode_steps_is_the_default_episode():
    spec = gym.spec(TRACK)
    assert spec.max_episode_steps == tracking.MAX_EPISODE_STEPS == 400
    env = gym.make(TRACK)
    try:
        assert isinstance(env, TimeLimit) and env._max_episode_steps == 400
        assert env.unwrapped.n_steps == 400  # the env's own truncation: the same step
    finally:
        env.close()


@pytest.mark.parametrize("fast", [True, False])
def test_reward_terms_in_info_sum_to_the_reward(fast):
    """Each step's info holds the three terms; they add up to the reward, the effort term is
    the scaled mean squared action and the termination term charges the remaining steps."""
    env = gym.make(TRACK, fast=fast, family="point_to_point", duration=0.3, max_error=0.004)
    try:
        env.reset(seed=2)
        u = env.unwrapped
        rng = np.random.default_rng(0)
        for k in range(1, u.n_steps + 1):
            a = rng.uniform(-1, 1, 3).astype(np.float32)
            _, r, term, trunc, info = env.step(a)
            assert r == info["reward_error"] + info["reward_effort"] + info["reward_termination"]
            assert info["reward_error"] == pytest.approx(-min(info["error"], u.max_error)
                                                         / u.error_scale, rel=1e-12)
            assert info["reward_effort"] == pytest.approx(
                -u.effort_weight * np.mean(np.asarray(a, dtype=float) ** 2), rel=1e-12)
            if term:
                worst = u.max_error / u.error_scale + u.effort_weight
                assert info["reward_termination"] == pytest.approx(-worst * (u.n_steps - k))
                assert info["reward_termination"] < 0
                break
            assert info["reward_termination"] == 0.0
        assert term, "max_error 4 mm under random duties: the episode must fail"
    finally:
        env.close()


def _run(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        rows.append(np.concatenate([obs, [r, term, trunc]]))
        if term or trunc:
            break
    return np.array(rows[1:]), rows[0]


@pytest.mark.parametrize("fast", [True, False])
def test_time_limit_of_gym_make_keeps_the_episode(fast):
    """gym.make's TimeLimit (400 steps) ends the default episode where the env itself does:
    the same observations, rewards and ends as the unwrapped env, truncated at step 400."""
    actions = np.tile(np.array([0.2, 0.1, 0.15], dtype=np.float32), (410, 1))
    wrapped = gym.make(TRACK, fast=fast, family="ellipse", max_error=1.0)  # no early end
    bare = TrackEnv(fast=fast, family="ellipse", max_error=1.0)
    try:
        a, a0 = _run(wrapped, 3, actions)
        b, b0 = _run(bare, 3, actions)
    finally:
        wrapped.close()
        bare.close()
    np.testing.assert_array_equal(a0, b0)
    np.testing.assert_array_equal(a, b)
    assert len(a) == 400 and a[-1, -1] == 1.0 and not a[:-1, -2:].any()


def test_a_terminating_last_step_is_truncated_too():
    """As TimeLimit does: a step that terminates on the last step also truncates, on the
    plain and compiled paths, through gym.make and on the vector env."""
    kwargs = {"duration": 0.005, "max_error": 1e-7}  # one step; any error ends it
    a = np.full(3, -1.0, dtype=np.float32)
    ends = []
    for fast in (True, False):
        for env in (gym.make(TRACK, fast=fast, **kwargs), TrackEnv(fast=fast, **kwargs)):
            env.reset(seed=0)
            _, r, term, trunc, info = env.step(a)
            ends.append((term, trunc, r, info["reward_termination"]))
            env.close()
    vec = TrackVecEnv(2, **kwargs)
    vec.reset(seed=0)
    _, r, term, trunc, info = vec.step(np.tile(a, (2, 1)))
    ends.append((bool(term[0]), bool(trunc[0]), float(r[0]), info["reward_termination"][0]))
    vec.close()
    for end in ends:
        assert end[:2] == (True, True)
        assert end[3] == 0.0  # no step left to charge
    np.testing.assert_allclose([e[2] for e in ends], ends[0][2], rtol=1e-12)


def test_vector_env_time_limit_as_gym_make():
    """make_vec passes the registered max_episode_steps to TrackVecEnv; a shorter limit given
    to both truncates each robot where TimeLimit truncates a lone Track-v0, and the reward
    terms come with masks (False for the robots a NEXT_STEP step reset)."""
    kwargs = {"family": "random", "max_error": 1.0, "duration": 0.2}  # 40 steps
    vec = gym.make_vec(TRACK, num_envs=2, vectorization_mode="vector_entry_point", **kwargs)
    assert vec.unwrapped.max_episode_steps == 400
    vec.close()
    lone = gym.make(TRACK, max_episode_steps=15, **kwargs)
    vec = TrackVecEnv(2, max_episode_steps=15, **kwargs)
    try:
        lone.reset(seed=5)
        vec.reset(seed=5)
        a = np.array([0.1, -0.1, 0.2], dtype=np.float32)
        for k in range(1, 17):
            obs, r, term, trunc, info = vec.step(np.tile(a, (2, 1)))
            if k <= 15:
                lo, lr, lterm, ltrunc, linfo = lone.step(a)
                np.testing.assert_array_equal(obs[0], lo)
                assert r[0] == lr and (term[0], trunc[0]) == (lterm, ltrunc) == (False, k == 15)
                for key in TERMS:
                    assert info[key][0] == linfo[key] and info["_" + key].all()
            else:  # the step after the end resets: no reward terms of theirs
                assert r[0] == 0.0 and not info["_reward_error"].any()
                assert (info["reward_error"] == 0.0).all()
    finally:
        lone.close()
        vec.close()


def test_dm_env_and_track_v0_share_the_task():
    """The same spec: argument checks, defaults, observation bounds, episode length."""
    dm = dm_tracking.load("original", random=0)
    gym_env = TrackEnv()
    try:
        a, b = dm.task.task, gym_env.task
        for name in ("family", "duration", "control_period", "duty_limit", "error_scale",
                     "effort_weight", "max_error", "n_steps", "worst"):
            assert getattr(a, name) == getattr(b, name), name
        low = np.concatenate([dm.observation_spec()[k].minimum for k in tracking.OBSERVATION_KEYS])
        high = np.concatenate([dm.observation_spec()[k].maximum
                               for k in tracking.OBSERVATION_KEYS])
        np.testing.assert_array_equal(low.astype(np.float32), gym_env.observation_space.low)
        np.testing.assert_array_equal(high.astype(np.float32), gym_env.observation_space.high)
    finally:
        gym_env.close()
    with pytest.raises(ValueError, match="duration must be positive"):
        dm_tracking.load("original", duration=-1.0)
    with pytest.raises(ValueError, match="duty_limit"):
        dm_tracking.load("original", duty_limit=2.0)


@pytest.mark.parametrize(("family", "policy", "max_error"),
                         [("ellipse", "pd", 0.05), ("point_to_point", "pd", 0.05),
                          ("random", "random", 0.02)])
def test_dm_env_steps_as_track_v0(family, policy, max_error):
    """Given Track-v0's reference, the dm_env version observes and rewards what Track-v0's
    plain path does, step for step, to the end of the episode (the same physics, encoders,
    velocity estimate, forward geometry and task): the two cannot drift apart. A PD policy
    (the recorded episodes') runs to the time limit, random duties fail early."""
    kwargs = {"family": family, "duration": 0.5, "max_error": max_error}
    track = TrackEnv(fast=False, **kwargs)
    dm = dm_tracking.load("original", random=0, **kwargs)
    try:
        obs, _ = track.reset(seed=1)
        ts = dm.reset()
        dm.task.reference = track.reference  # the same draw (the generators differ)
        rng = np.random.default_rng(4)
        steps = 0
        while True:
            a = (_RECORDER._pd(track, obs, rng) if policy == "pd"
                 else rng.uniform(-1, 1, 3).astype(np.float32))
            obs, r, term, trunc, info = track.step(a)
            ts = dm.step(np.asarray(a, dtype=float))
            flat = np.concatenate([ts.observation[k] for k in tracking.OBSERVATION_KEYS])
            np.testing.assert_allclose(flat, obs, rtol=1e-6, atol=1e-7)  # float32 rounding
            assert ts.reward == pytest.approx(r, rel=1e-9, abs=1e-12)
            terms = dm.task.reward_terms()
            for key in TERMS:
                assert terms[key] == pytest.approx(info[key], rel=1e-9, abs=1e-12)
            steps += 1
            if term or trunc:
                break
            assert ts.mid()
        assert ts.last() and ts.discount == (0.0 if term else 1.0)
        assert (steps, trunc) == ((track.n_steps, True) if policy == "pd" else (steps, False))
        assert steps > 5
    finally:
        track.close()

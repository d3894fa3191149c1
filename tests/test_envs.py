"""Contract tests of the Gymnasium environments: check_env on gym.make, vector envs, seeding,
references and rendering. Episodes and segments are short to keep the suite fast."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import falcon_twin.envs
from falcon_twin import FalconParams, workspace
from falcon_twin.envs import references

TRACK = "FalconTwin/Track-v0"
TUNE = "FalconTwin/GainTuning-v0"
SHORT = {
    TRACK: {"duration": 0.1},
    TUNE: {"segment_duration": 0.15, "segments": 2},
}


def test_ids_are_registered_with_lazy_entry_points():
    assert set(falcon_twin.envs.ENV_IDS) == {TRACK, TUNE}
    for env_id in falcon_twin.envs.ENV_IDS:
        assert isinstance(gym.spec(env_id).entry_point, str)


@pytest.mark.parametrize("env_id", [TRACK, TUNE])
@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
def test_check_env_on_gym_make(env_id):
    env = gym.make(env_id, **SHORT[env_id])
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", [TRACK, TUNE])
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec(env_id, mode):
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, **SHORT[env_id])
    try:
        obs, _ = envs.reset(seed=[1, 2])
        assert obs.shape == (2, *envs.single_observation_space.shape)
        for _ in range(2):
            obs, rew, term, trunc, _ = envs.step(envs.action_space.sample())
            assert obs.shape[0] == rew.shape[0] == 2
            assert np.all(np.isfinite(rew))
    finally:
        envs.close()


def _episode(env_id, seed, **kwargs):
    env = gym.make(env_id, **{**SHORT[env_id], **kwargs})
    actions = np.random.default_rng(123).uniform(-1, 1, size=(50, 3)).astype(np.float32)
    try:
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            obs, r, term, trunc, info = env.step(a)
            out += [obs, np.array([r])]
            if term or trunc:
                break
        return out
    finally:
        env.close()


@pytest.mark.parametrize("env_id", [TRACK, TUNE])
def test_same_seed_same_episode(env_id):
    a = _episode(env_id, 7)
    b = _episode(env_id, 7)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_different_seeds_draw_different_references():
    ref = []
    for seed in (1, 2):
        env = gym.make(TRACK, family="random", duration=0.5)
        env.reset(seed=seed)
        ref.append(env.unwrapped.reference(0.4)[0])
        env.close()
    assert np.linalg.norm(ref[0] - ref[1]) > 1e-4


def test_track_zero_action_falls_and_reward_is_minus_the_error():
    """Unpowered motors let gravity pull the platform off a resting reference; the reward is
    minus the scaled true error (no effort at zero duty) and grows with the error."""
    env = gym.make(TRACK, family="point_to_point", duration=0.3)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        errors, rewards = [], []
        for _ in range(20):
            _, r, term, _, info = env.step(np.zeros(3, dtype=np.float32))
            errors.append(info["error"])
            rewards.append(r)
            assert r == pytest.approx(-min(info["error"], u.max_error) / u.error_scale)
            if term:
                break
        assert errors[-1] > errors[0] + 1e-3  # fell by more than a millimetre
        assert rewards[-1] < rewards[0]
    finally:
        env.close()


def test_track_termination_charges_the_remaining_steps():
    env = gym.make(TRACK, family="point_to_point", duration=0.5, max_error=0.002)
    try:
        env.reset(seed=0)
        u = env.unwrapped
        for k in range(1, u.n_steps + 1):  # noqa: B007 (k is used after the loop)
            _, r, term, trunc, info = env.step(-np.ones(3, dtype=np.float32))
            if term:
                break
        assert term and not trunc and info["error"] > 0.002
        worst = u.max_error / u.error_scale + u.effort_weight
        assert r <= -worst * (u.n_steps - k) + 1e-9
    finally:
        env.close()


def test_env_arguments_robot_preset_and_file(tmp_path):
    p = FalconParams.preset("optimized")
    path = p.save(tmp_path / "robot.toml")
    env = gym.make(TRACK, params_file=str(path), duration=0.05)
    assert env.unwrapped.params == p
    env.close()
    with pytest.raises(ValueError, match="unknown preset"):
        gym.make(TRACK, preset="nope")
    with pytest.raises(ValueError, match="does not exist"):
        gym.make(TUNE, params_file=str(tmp_path / "missing.toml"))
    with pytest.raises(ValueError, match="family"):
        gym.make(TRACK, family="zigzag")


@pytest.mark.parametrize("preset", ["original", "optimized"])
@pytest.mark.parametrize("family", references.FAMILIES)
def test_references_start_at_start_and_stay_usable(preset, family):
    p = FalconParams.preset(preset)
    start = workspace.home_position(p) + np.array([0.0, 0.0, 1e-3])
    traj = references.make_reference(family, p, np.random.default_rng(5), 3.0, start=start)
    x0, v0 = traj(0.0)
    np.testing.assert_allclose(x0, start, atol=1e-12)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    t = np.linspace(0, 3.0, 301)
    x, v = traj(t)
    assert np.all(workspace.usable(p, x))
    # the rate is the derivative of the position (with_lead_in joins a rest-to-rest lead-in to
    # the moving ellipse: one velocity step at the joint)
    bad = np.any(np.abs(np.gradient(x, t, axis=0) - v) > 2e-3, axis=1)
    assert bad.sum() <= 2, t[bad]


def test_biopsy_targets_are_usable_and_separated():
    p = FalconParams.preset("original")
    targets = references.biopsy_targets(p, np.random.default_rng(0), 8, radius=0.03)
    assert targets.shape == (8, 3)
    assert np.all(workspace.usable(p, targets))
    assert np.all(np.linalg.norm(np.diff(targets, axis=0), axis=1) >= 0.01)
    home = workspace.home_position(p)
    assert np.all(np.linalg.norm(targets - home, axis=1) <= 0.03 + 1e-12)
    with pytest.raises(ValueError, match="n must be"):
        references.biopsy_targets(p, np.random.default_rng(0), 0)


_RENDER_PROBE = textwrap.dedent("""
    import mujoco
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom size="0.1"/></worldbody></mujoco>')
    r = mujoco.Renderer(m, 16, 16)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    r.update_scene(d)
    r.render()
""")

_RENDER_ENV = textwrap.dedent("""
    import numpy as np, gymnasium as gym, falcon_twin.envs
    env = gym.make("FalconTwin/Track-v0", render_mode="rgb_array", width=96, height=72,
                   duration=0.2)
    env.reset(seed=0)
    a = env.render()
    assert a.shape == (72, 96, 3) and a.dtype == np.uint8, (a.shape, a.dtype)
    assert a.std() > 1.0, "blank frame"
    for _ in range(30):
        env.step(-np.ones(3, dtype=np.float32))
    b = env.render()
    assert np.abs(a.astype(int) - b.astype(int)).sum() > 0, "the robot moved but the frame did not"
    env.close()
    print("RENDER_OK")
""")


def _gl_backend() -> str | None:
    for gl in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": gl}
        r = subprocess.run([sys.executable, "-c", _RENDER_PROBE], env=env, capture_output=True,
                           timeout=120)
        if r.returncode == 0:
            return gl
    return None


def test_rgb_array_render():
    gl = _gl_backend()
    if gl is None:
        pytest.skip("no headless GL backend: MuJoCo's offscreen renderer failed with "
                    "MUJOCO_GL=egl and MUJOCO_GL=osmesa (install libegl1 or libosmesa6)")
    r = subprocess.run([sys.executable, "-c", _RENDER_ENV], env={**os.environ, "MUJOCO_GL": gl},
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "RENDER_OK" in r.stdout, r.stderr[-2000:]

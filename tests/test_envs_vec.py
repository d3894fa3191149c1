"""The compiled Track-v0 path and the batched env against their references: episodes recorded on
the plain implementation (``tests/data/track_v0_episodes.npz``, made by
``tests/data/record_track_v0.py``), the plain path itself, lone plants and lone envs."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import falcon_twin.envs  # noqa: F401  (registers FalconTwin/*)
from falcon_twin import FalconParams, workspace
from falcon_twin.envs.track_fast import FastUsable
from falcon_twin.envs.track_vec import TrackVecEnv
from falcon_twin.plant import Plant
from falcon_twin.plant.batch import BatchPlant

TRACK = "FalconTwin/Track-v0"
DATA_FILE = Path(__file__).parent / "data" / "track_v0_episodes.npz"
DATA = np.load(DATA_FILE)
META = json.loads(str(DATA["meta"]))
CASES = META["cases"]
_spec = importlib.util.spec_from_file_location("record_track_v0",
                                               DATA_FILE.with_name("record_track_v0.py"))
RECORDER = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(RECORDER)


def _same(obs, expected):
    """Observations equal bit for bit, except the platform estimate (columns 6-8) within
    1e-12 m: the compiled Newton's ``hypot`` is the C library's, CPython's ``math.hypot`` its
    own, so the two can differ by an ulp (seen near x = 0, at 1e-18 m). Rewards and errors of
    the two paths are compared to 1e-12 relative with :func:`_close`: the compiled distance
    ``sqrt(dot(d, d))`` runs SciPy's BLAS, ``np.linalg.norm`` NumPy's, and the two can round
    the last bit differently (seen: 0.0003579075929036356 against ...3556)."""
    obs, expected = np.asarray(obs), np.asarray(expected)
    np.testing.assert_array_equal(np.delete(obs, [6, 7, 8], axis=-1),
                                  np.delete(expected, [6, 7, 8], axis=-1))
    np.testing.assert_allclose(obs[..., 6:9], expected[..., 6:9], rtol=0, atol=1e-12)


def _close(values, expected):
    np.testing.assert_allclose(np.asarray(values, dtype=float),
                               np.asarray(expected, dtype=float), rtol=1e-12, atol=0)


def _replay(case, fast):
    name = case["name"]
    env = gym.make(TRACK, fast=fast, **case["kwargs"])
    try:
        assert env.unwrapped.fast is fast
        obs, info = env.reset(seed=case["seed"], options=case["options"])
        observations, rewards, errors = [obs], [], [info["error"]]
        for a in DATA[f"{name}/actions"]:
            obs, r, term, trunc, info = env.step(a)
            observations.append(obs)
            rewards.append(r)
            errors.append(info["error"])
        return (np.array(observations), np.array(rewards), np.array(errors), [term, trunc],
                info["family"])
    finally:
        env.close()


@pytest.mark.parametrize("case", CASES, ids=[c["name"] for c in CASES])
def test_track_v0_compiled_path_replays_the_plain_path(case):
    """On the recorded actions: the compiled path's observations, rewards, errors and ends equal
    the plain path's (to the rounding of :func:`_same`), and the plain path's equal the
    recording's bit for bit (on the model they were recorded on)."""
    compiled, plain = _replay(case, True), _replay(case, False)
    _same(compiled[0], plain[0])
    _close(compiled[1], plain[1])  # rewards
    _close(compiled[2], plain[2])  # true errors
    assert compiled[3:] == plain[3:]  # how it ended, the family
    name = case["name"]
    now = RECORDER.model_fingerprint()
    if now != META["model"]:
        pytest.fail(f"the generated model (or MuJoCo) changed since {DATA_FILE.name} was "
                    f"recorded (fingerprint {META['model']}, now {now}); the two paths still "
                    "agree. If the change is intended, record again: .venv/bin/python "
                    "tests/data/record_track_v0.py")
    obs, rewards, errors, end, family = plain
    assert family == str(DATA[f"{name}/family"])
    np.testing.assert_array_equal(obs, DATA[f"{name}/obs"])
    np.testing.assert_array_equal(rewards, DATA[f"{name}/rewards"])
    np.testing.assert_array_equal(errors, DATA[f"{name}/errors"])
    assert end == DATA[f"{name}/end"].tolist()


def test_track_v0_compiled_equals_plain_beyond_the_end():
    """Stepped past truncation (the reference table grows) and with the board's PWM stage."""
    out = []
    for fast in (True, False):
        env = gym.make(TRACK, fast=fast, duration=0.05, family="random",
                       backend_kwargs={"pwm": "analogWrite"}).unwrapped
        obs, _ = env.reset(seed=4)
        rows = [obs]
        for _ in range(80):
            obs, r, term, trunc, info = env.step(np.array([0.3, 0.2, 0.25], dtype=np.float32))
            rows += [obs, np.array([r, term, trunc, info["error"], info["time"]])]
        out.append(rows)
        env.close()
    for x, y in zip(*out, strict=True):
        if len(x) == 15:
            _same(x, y)
        else:  # reward, ends, error, time
            _close(x, y)
            np.testing.assert_array_equal(x[1:3], y[1:3])


@pytest.mark.parametrize("encoder", ["quadrature", "single"])
def test_batch_plant_robot_steps_as_a_lone_plant(encoder):
    p = FalconParams.preset("original")
    batch = BatchPlant(p, 3, encoder=encoder)
    lone = Plant(p, encoder=encoder, pwm="ideal")
    rng = np.random.default_rng(0)
    for k in range(40):
        duty = rng.uniform(-1, 1, (3, 3))
        if k == 20:
            batch.home_one(1)
            lone.home()
        out = batch.step(duty, 5)
        lone.write(duty[1])
        s = lone.step(5)
        np.testing.assert_array_equal(batch.counts[1], s.counts)
        np.testing.assert_array_equal(out[1, 7:10], s.platform_xyz)
        np.testing.assert_array_equal(out[1, 1:4], s.theta1)
        assert batch.time[1] == s.time
    assert not np.array_equal(batch.counts[0], batch.counts[1])  # the robots are independent


def _lone_runs(seeds, actions, **kwargs):
    """Per robot: observations, rewards, terminations of a lone Track-v0 driven like one robot
    of a NEXT_STEP vector env (reset on the step after the end, reward 0 there)."""
    runs = []
    for i, seed in enumerate(seeds):
        env = gym.make(TRACK, **kwargs)
        obs, _ = env.reset(seed=seed)
        o, r, t, done = [obs], [], [], False
        for a in actions[:, i]:
            if done:
                obs, _ = env.reset()
                rew, term, trunc = 0.0, False, False
            else:
                obs, rew, term, trunc, _ = env.step(a)
            done = term or trunc
            o.append(obs)
            r.append(rew)
            t.append(term)
        runs.append((np.array(o), np.array(r), np.array(t)))
        env.close()
    return runs


def test_vector_env_robot_equals_a_lone_env():
    """Each robot of make_vec(vector_entry_point) is a Track-v0 with seed + i, through
    terminations, truncations and NEXT_STEP autoresets."""
    n, kwargs = 3, {"duration": 0.15}
    envs = gym.make_vec(TRACK, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(envs.unwrapped, TrackVecEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    actions = np.random.default_rng(1).uniform(-1, 1, (70, n, 3)).astype(np.float32)
    actions[:, 2] *= 0.1  # gentle: robot 2 reaches truncation
    try:
        obs, info = envs.reset(seed=20)
        assert obs.shape == (n, 15) and info["_error"].all()
        o, r, t, tr = [obs], [], [], []
        for a in actions:
            obs, rew, term, trunc, info = envs.step(a)
            o.append(obs)
            r.append(rew)
            t.append(term)
            tr.append(trunc)
    finally:
        envs.close()
    o, r, t = np.array(o), np.array(r), np.array(t)
    assert t.any() and np.array(tr).any()
    for i, (lo, lr, lt) in enumerate(_lone_runs([20 + i for i in range(n)], actions, **kwargs)):
        np.testing.assert_array_equal(o[:, i], lo)  # one compiled path: bit for bit
        np.testing.assert_array_equal(r[:, i], lr)
        np.testing.assert_array_equal(t[:, i], lt)


@pytest.mark.parametrize("n", [1, 3])  # one robot: TrackRobots' lone path
def test_vector_env_info_is_the_lone_envs_info(n):
    """info of a NEXT_STEP vector env: per robot the values of a lone Track-v0's info (the
    reset's after a reset, the step's after a step), each key with its mask (False only for
    the reward terms of the robots that a step reset), new arrays every call."""
    kwargs = {"duration": 0.1, "family": "mixed"}
    actions = np.random.default_rng(6).uniform(-1, 1, (45, n, 3)).astype(np.float32)
    vec = TrackVecEnv(n, **kwargs)
    lone = [gym.make(TRACK, **kwargs) for _ in range(n)]
    try:
        _, info = vec.reset(seed=40)
        lone_info = [env.reset(seed=40 + i)[1] for i, env in enumerate(lone)]
        done, was_reset, kept, resets = [False] * n, [True] * n, [], 0
        for a in actions:
            for i in range(n):
                keys = set(lone_info[i])
                for key in keys:
                    np.testing.assert_array_equal(info[key][i], lone_info[i][key], err_msg=key)
                    assert info["_" + key][i]
                rewards = {"reward_error", "reward_effort", "reward_termination"}
                assert {k for k in info if not k.startswith("_")} == keys | (
                    rewards if kept else set())
                if kept and was_reset[i]:  # reset by the step: no reward terms of its own
                    assert not any(info["_" + k][i] for k in rewards)
                    assert all(info[k][i] == 0.0 for k in rewards)
            kept.append(info)
            _, _, term, trunc, info = vec.step(a)
            for i, env in enumerate(lone):
                was_reset[i] = done[i]
                if done[i]:
                    lone_info[i] = env.reset()[1]
                    done[i] = False
                    resets += 1
                else:
                    _, _, t, tr, lone_info[i] = env.step(a[i])
                    done[i] = t or tr
                    assert (t, tr) == (term[i], trunc[i])
        assert resets >= 2
        assert kept[1]["error"] is not kept[2]["error"]
        assert not np.shares_memory(kept[1]["error"], kept[2]["error"])
    finally:
        vec.close()
        for env in lone:
            env.close()


def _narrow_theta1(robots, half_width):
    """Narrows the usable theta1 range of TrackRobots' draws to home +- half_width rad (about
    four draws in ten of a random reference then leave it)."""
    lim = robots.usable.lim
    lim[0], lim[1] = robots.home_theta1[0] - half_width, robots.home_theta1[0] + half_width


def test_vector_env_redraws_as_a_lone_env():
    """A robot reset by NEXT_STEP autoreset whose first draw fails the usable check (checked in
    the batch kernel) draws again from its generator as a lone Track-v0 does: same draws,
    same observations and rewards."""
    n, kwargs = 3, {"duration": 0.3, "family": "random"}
    actions = np.random.default_rng(4).uniform(-1, 1, (120, n, 3)).astype(np.float32)
    vec = TrackVecEnv(n, **kwargs)
    _narrow_theta1(vec.robots, 0.15)
    draw, tried = vec.robots.draws.draw, []

    def counted(family, rng, **kw):
        tried.append(kw.get("tried", 0))
        return draw(family, rng, **kw)

    vec.robots.draws.draw = counted
    obs, _ = vec.reset(seed=30)
    o, r = [obs], []
    for a in actions:
        obs, rew, _, _, _ = vec.step(a)
        o.append(obs)
        r.append(rew)
    vec.close()
    assert 1 in tried  # a first draw failed in the kernel and was redrawn
    o, r = np.array(o), np.array(r)
    for i in range(n):
        env = gym.make(TRACK, **kwargs)
        _narrow_theta1(env.unwrapped._robots, 0.15)
        lone_obs, _ = env.reset(seed=30 + i)
        lo, lr, done = [lone_obs], [], False
        for a in actions[:, i]:
            if done:
                lone_obs, _ = env.reset()
                rew = 0.0
                done = False
            else:
                lone_obs, rew, term, trunc, _ = env.step(a)
                done = term or trunc
            lo.append(lone_obs)
            lr.append(rew)
        env.close()
        np.testing.assert_array_equal(o[:, i], np.array(lo))
        np.testing.assert_array_equal(r[:, i], np.array(lr))


def test_vector_env_same_step_and_disabled_autoreset():
    n = 2
    actions = np.ones((n, 3), dtype=np.float32)
    same = TrackVecEnv(n, duration=0.2, autoreset_mode="SameStep")
    lone = gym.make(TRACK, duration=0.2)
    obs, _ = same.reset(seed=3)
    lone_obs, _ = lone.reset(seed=3)
    np.testing.assert_array_equal(obs[0], lone_obs)
    for _ in range(40):
        obs, rew, term, trunc, info = same.step(actions)
        lone_obs, lone_rew, lone_term, lone_trunc, _ = lone.step(actions[0])
        assert rew[0] == lone_rew
        if lone_term or lone_trunc:
            break
    assert term[0] and info["_final_obs"][0]
    np.testing.assert_array_equal(info["final_obs"][0], lone_obs)
    np.testing.assert_array_equal(obs[0], lone.reset()[0])  # the next episode's first
    same.close()
    lone.close()

    off = TrackVecEnv(n, duration=0.2, autoreset_mode=AutoresetMode.DISABLED)
    off.reset(seed=3)
    for _ in range(40):
        _, _, term, trunc, _ = off.step(actions)
        if (term | trunc).any():
            break
    with pytest.raises(RuntimeError, match="reset them"):
        off.step(actions)
    obs, _ = off.reset(options={"reset_mask": term | trunc})
    off.step(actions)
    off.close()


def test_vector_env_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        TrackVecEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        TrackVecEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="backend keywords"):
        TrackVecEnv(2, backend_kwargs={"direction_latch": True})
    with pytest.raises(ValueError, match="family"):
        TrackVecEnv(2, family="zigzag")


@pytest.mark.parametrize("preset", ["original", "optimized"])
def test_fast_usable_decides_as_workspace_usable(preset):
    p = FalconParams.preset(preset)
    x = workspace.home_position(p) + np.random.default_rng(2).uniform(-0.15, 0.15, (40000, 3))
    expected = workspace.usable(p, x)
    assert 0.05 < expected.mean() < 0.95
    np.testing.assert_array_equal(FastUsable(p)(p, x), expected)


@pytest.mark.parametrize("preset", ["original", "novint"])
@pytest.mark.parametrize("family", ["ellipse", "random", "point_to_point"])
def test_compiled_references_draw_as_make_reference(preset, family):
    """The compiled draw (FastReferences) makes make_reference's generator calls in the same
    order and its references equal the plain ones bit for bit: on the step times, on the
    usable check's samples and off both grids."""
    from falcon_twin.envs import references
    from falcon_twin.envs.track_fast import TrackRobots
    from falcon_twin.envs.track_v0 import track_settings

    s = track_settings(preset)
    rob = TrackRobots(s, 1)
    off = np.random.default_rng(0).uniform(0.0, 3.0 * s.duration, 40)
    for seed in range(40):
        r_plain, r_fast = np.random.default_rng(seed), np.random.default_rng(seed)
        ref = references.make_reference(family, s.params, r_plain, s.duration, start=rob.start)
        fast = rob.draws.draw(family, r_fast)
        assert r_plain.integers(1 << 62) == r_fast.integers(1 << 62)  # same draws consumed
        assert fast.duration == ref.duration
        for x, y in zip(ref(rob.step_grid[:, 0]), fast.fill(rob.step_grid), strict=True):
            np.testing.assert_array_equal(x, y)
        for t in (rob.draws.check_grid[:, 0], off, 0.4):
            for x, y in zip(ref(t), fast(t), strict=True):
                np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("family", ["mixed", "ellipse", "random", "point_to_point"])
def test_compiled_draws_are_numpys(family):
    """draw_kinds (the family and an ellipse or random spec drawn by compiled code on the
    generator's own state) takes the draws of episode_family and FastReferences.spec: the same
    kinds and specs, and the generator's state after them is NumPy's, over many seeds and
    successive draws on one generator (a point-to-point spec stays NumPy's, drawn after)."""
    from falcon_twin.envs.references_fast import _KIND, draw_kinds, state_address
    from falcon_twin.envs.track_fast import TrackRobots
    from falcon_twin.envs.track_v0 import track_settings

    s = track_settings("original")
    d = TrackRobots(s, 1).draws
    kinds, specs = np.zeros(1, dtype=np.int64), np.zeros((1, d.spec_size))
    seen = set()
    for seed in range(300):
        ref, fast = np.random.default_rng(seed), np.random.default_rng(seed)
        state = np.array([state_address(fast)])
        for _ in range(4):
            name = s.episode_family(ref, family)
            expected, _ = d.spec(name, ref)
            kinds[0] = -1 if family == "mixed" else _KIND[family]
            specs[:] = np.nan
            draw_kinds(state, np.ones(1, dtype=bool), kinds, d.start, d.home, specs)
            assert kinds[0] == _KIND[name]
            seen.add(name)
            got = d.spec(name, fast)[0] if name == "point_to_point" else specs[0, :len(expected)]
            np.testing.assert_array_equal(got, expected)
            assert fast.bit_generator.state == ref.bit_generator.state
    assert len(seen) == (3 if family == "mixed" else 1)
    assert state_address(np.random.Generator(np.random.Philox(0))) == 0  # NumPy draws only


def test_compiled_ball_draws_are_numpys():
    """The compiled normal (NumPy's ziggurat, its rare tail beyond 3.65 included) and uniform
    draws of biopsy_targets' candidates: NumPy's values and generator state; a generator that
    is not PCG64 takes NumPy's draws, with the same references."""
    from falcon_twin.envs import references
    from falcon_twin.envs.references_fast import _ball_draws, state_address
    from falcon_twin.envs.track_fast import TrackRobots
    from falcon_twin.envs.track_v0 import track_settings

    d, u = np.empty((64, 3)), np.empty((64, 1))
    tail = 0
    for seed in range(400):
        ref, fast = np.random.default_rng(seed), np.random.default_rng(seed)
        for _ in range(4):
            expected = ref.normal(size=(64, 3)), ref.uniform(size=(64, 1))
            _ball_draws(state_address(fast), d, u)
            np.testing.assert_array_equal(d, expected[0])
            np.testing.assert_array_equal(u, expected[1])
            tail += np.count_nonzero(np.abs(d) > 3.6541528853610088)
        assert fast.bit_generator.state == ref.bit_generator.state
    assert tail > 0
    s = track_settings("original")
    rob = TrackRobots(s, 1)
    for seed in range(5):
        r_plain, r_fast = (np.random.Generator(np.random.Philox(seed)) for _ in range(2))
        plain = references.make_reference("point_to_point", s.params, r_plain, s.duration,
                                          start=rob.start)
        fast = rob.draws.draw("point_to_point", r_fast)
        for x, y in zip(plain(rob.step_grid[:, 0]), fast.fill(rob.step_grid), strict=True):
            np.testing.assert_array_equal(x, y)

"""Gain box, gains files, and gain tuning through GainTuning-v0 (the held-out check is slow)."""

from __future__ import annotations

import numpy as np
import pytest

from falcon_twin.envs import gains as gain_box


def test_action_box_is_log_scaled_and_round_trips():
    lo = gain_box.from_action(-np.ones(3))
    hi = gain_box.from_action(np.ones(3))
    mid = gain_box.from_action(np.zeros(3))
    for k in gain_box.GAIN_NAMES:
        assert lo[k] == pytest.approx(gain_box.BOUNDS[k][0])
        assert hi[k] == pytest.approx(gain_box.BOUNDS[k][1])
        assert mid[k] == pytest.approx(np.sqrt(lo[k] * hi[k]))  # geometric mean
    g = {"kp": 812.5, "ki": 2400.0, "kd": 9.1}
    back = gain_box.from_action(gain_box.to_action(g))
    assert back == pytest.approx(g, rel=1e-12)
    assert gain_box.from_action(5 * np.ones(3)) == pytest.approx(hi)  # clipped
    with pytest.raises(ValueError, match="shape"):
        gain_box.from_action(np.zeros(2))


def test_hand_tuned_defaults_are_the_ellipse_experiments():
    from falcon_twin.experiments.ellipse import GAINS

    assert gain_box.hand_tuned() == {k: float(GAINS[k]) for k in gain_box.GAIN_NAMES}


def test_gains_file_round_trip_and_errors(tmp_path):
    g = {"kp": 812.5, "ki": 2400.0, "kd": 9.125}
    path = gain_box.save_gains(tmp_path / "g.toml", g, robot="original",
                               tuning={"evaluations": 12, "optimiser": "Nelder-Mead"})
    assert gain_box.load_gains(path) == g
    assert gain_box.load_gains(path, robot="original") == g
    with pytest.raises(ValueError, match="tuned for robot 'original'"):
        gain_box.load_gains(path, robot="optimized")
    with pytest.raises(ValueError, match="outside"):
        gain_box.save_gains(tmp_path / "bad.toml", {**g, "kp": 1e9}, robot="original")
    bad = tmp_path / "bad.toml"
    bad.write_text('controller = "haptic"\nrobot = "x"\n[gains]\nkp = 100.0\n')
    with pytest.raises(ValueError, match="lack ki, kd"):
        gain_box.load_gains(bad)
    bad.write_text("controller = [")
    with pytest.raises(ValueError, match="not valid TOML"):
        gain_box.load_gains(bad)
    bad.write_text('controller = "velocity"\n[gains]\nkp = 1.0\nki = 1.0\nkd = 1.0\n')
    with pytest.raises(ValueError, match="controller must be 'haptic'"):
        gain_box.load_gains(bad)


def test_loaded_gains_feed_the_ellipse_experiment(tmp_path):
    """The hook: a gains file becomes the gains of the ellipse experiment's cases."""
    from falcon_twin.experiments.ellipse import default_cases

    g = {"kp": 812.5, "ki": 2400.0, "kd": 9.125}
    path = gain_box.save_gains(tmp_path / "g.toml", g, robot="original")
    cases = default_cases(("original",), gains=gain_box.load_gains(path))
    pid = [c for c in cases if c.label.endswith("PID")][0]
    assert (pid.kp, pid.ki, pid.kd) == (g["kp"], g["ki"], g["kd"])


def test_gain_tuning_rewards_rank_gains():
    """Much stiffer gains track a segment better than very soft ones (same seed, same segment)."""
    import gymnasium as gym

    import falcon_twin.envs  # noqa: F401

    env = gym.make("FalconTwin/GainTuning-v0", segment_duration=0.6, segments=1)
    try:
        rewards = []
        for g in ({"kp": 30.0, "ki": 20.0, "kd": 0.5}, {"kp": 2000.0, "ki": 8000.0, "kd": 12.0}):
            env.reset(seed=3)
            obs, r, term, trunc, info = env.step(gain_box.to_action(g).astype(np.float32))
            assert trunc and not term
            assert obs[0:3] == pytest.approx(info["rmse_mm"], rel=1e-5)
            rewards.append(r)
        assert rewards[1] > rewards[0]
    finally:
        env.close()


def test_cli_tune_writes_a_loadable_gains_file(tmp_path, capsys):
    from falcon_twin import cli

    rc = cli.main(["tune", "--preset", "original", "--out", str(tmp_path), "--maxfev", "2",
                   "--segments", "1", "--segment-duration", "0.2", "--heldout-duration", "0.3",
                   "--ellipse-duration", "0.3", "--no-progress"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "held-out RMSE" in out and "Fig 19 ellipse RMSE" in out
    g = gain_box.load_gains(tmp_path / "gains_original.toml", robot="original")
    assert set(g) == set(gain_box.GAIN_NAMES)
    assert (tmp_path / "metrics.json").is_file()


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["original", "optimized"])
def test_tuned_gains_cut_heldout_rmse_by_30_percent(robot, tmp_path):
    """Tuned on random paths and biopsy point-to-point moves, checked on held-out ones."""
    from falcon_twin.envs.tuning import tune_robot

    r = tune_robot(robot, tmp_path, heldout_duration=2.0, ellipse_duration=None, maxfev=10,
                   segments=2, segment_duration=1.0, seed=0, progress=False)
    assert not r["heldout_tuned"]["unstable"], r["heldout_tuned"]["reason"]
    assert r["training_cost_mm"] <= r["default_training_cost_mm"]
    assert r["heldout_rmse_cut_percent"] >= 30.0, r
    assert gain_box.load_gains(r["gains_file"], robot=robot) == pytest.approx(r["gains"])

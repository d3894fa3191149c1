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
    for edge in (lo, hi):  # the box's edges are gains a file accepts (exp/log round-off)
        gain_box.to_action(edge)
    with pytest.raises(ValueError, match="shape"):
        gain_box.from_action(np.zeros(2))


def test_hand_tuned_gains_track_a_segment():
    """The gains tuning starts from (control.gains.HAND_TUNED, which the ellipse experiment's
    PID case imports too) hold a GainTuning-v0 segment of each family: stable, unsaturated,
    within a few millimetres."""
    import gymnasium as gym

    import falcon_twin.envs  # noqa: F401

    g = gain_box.hand_tuned()
    env = gym.make("FalconTwin/GainTuning-v0", segment_duration=0.6, segments=2)
    try:
        env.reset(seed=3)
        families = set()
        for _ in range(2):
            _, _, _, _, info = env.step(gain_box.to_action(g).astype(np.float32))
            families.add(info["family"])
            assert not info["unstable"], info["reason"]
            assert info["saturation"] == 0.0
            assert info["rmse_norm_mm"] < 4.0 and info["max_error_mm"] < 7.0, info
        assert families == {"random", "point_to_point"}
    finally:
        env.close()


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


def _cli_tune(folder, workers: int, maxfev: int = 3) -> str:
    import contextlib
    import io

    from falcon_twin import cli

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cli.main(["tune", "--out", str(folder), "--maxfev", str(maxfev), "--segments", "2",
                       "--segment-duration", "0.2", "--heldout-duration", "0.3",
                       "--ellipse-duration", "0.3", "--quiet", "--workers", str(workers)])
    assert rc == 0, buf.getvalue()
    return buf.getvalue()


@pytest.fixture(scope="module")
def cli_serial(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune1")
    return folder, _cli_tune(folder, 1)


def test_cli_tune_writes_a_loadable_gains_file(cli_serial):
    folder, out = cli_serial
    assert "held-out RMSE" in out and "Fig 19 ellipse RMSE" in out
    assert "evaluations/s" in out and "(this process)" in out
    for robot in ("original", "optimized"):
        g = gain_box.load_gains(folder / f"gains_{robot}.toml", robot=robot)
        assert set(g) == set(gain_box.GAIN_NAMES)
    assert (folder / "metrics.json").is_file()


def test_cli_tune_on_two_workers_equals_one(cli_serial, tmp_path):
    """Both robots side by side on two processes, held-out and ellipse runs there too: the
    same gains files and figures as the serial run (timings aside)."""
    import json

    folder, _ = cli_serial
    out = _cli_tune(tmp_path, 2)
    assert "(2 worker processes)" in out
    timing = {"tune_seconds", "evaluations_per_second", "gains_file"}
    serial, pooled = (json.loads((f / "metrics.json").read_text())["robots"]
                      for f in (folder, tmp_path))
    assert [{k: v for k, v in r.items() if k not in timing} for r in pooled] == \
        [{k: v for k, v in r.items() if k not in timing} for r in serial]
    for robot in ("original", "optimized"):
        assert (tmp_path / f"gains_{robot}.toml").read_text() == \
            (folder / f"gains_{robot}.toml").read_text()


def test_cli_tune_refuses_zero_workers(capsys):
    from falcon_twin import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["tune", "--workers", "0"])
    assert exc.value.code == 2
    assert "--workers: must be a positive whole number, got '0'" in capsys.readouterr().err


#: docs/envs.md's tune table (``falcon-twin tune --maxfev 10 --segments 2 --segment-duration 1
#: --heldout-duration 2 --seed 0``), per robot: (kp, ki, kd), evaluations, training cost default
#: -> tuned, held-out RMSE default -> tuned, its cut in percent, the ellipse RMSE default -> tuned
PUBLISHED_TUNE = {
    "original": ((1589, 31698, 7.1), 9, (2.48, 0.315), (1.98, 0.228), 88, (0.133, 0.0816)),
    "optimized": ((1589, 31698, 7.1), 9, (2.72, 0.393), (1.93, 0.298), 85, (0.126, 0.173)),
}


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["original", "optimized"])
def test_tuned_gains_reproduce_the_published_table(robot, tmp_path):
    """Tuned on random paths and biopsy point-to-point moves, checked on held-out ones and on
    the Fig 19 ellipse: the run docs/envs.md publishes, to its printed digits (the run is
    seeded), and the held-out RMSE cut by at least 75 %."""
    from falcon_twin.experiments.tune import tune_robot

    r = tune_robot(robot, tmp_path, heldout_duration=2.0, maxfev=10, segments=2,
                   segment_duration=1.0, seed=0, progress=False)
    assert not r["heldout_tuned"]["unstable"], r["heldout_tuned"]["reason"]
    assert r["heldout_rmse_cut_percent"] >= 75.0, r
    gains, evaluations, training, heldout, cut, ellipse = PUBLISHED_TUNE[robot]
    got = r["gains"]
    assert (got["kp"], got["ki"]) == pytest.approx(gains[:2], abs=0.5), r  # printed N/m
    assert got["kd"] == pytest.approx(gains[2], abs=0.05), r
    assert r["evaluations"] == evaluations
    assert (r["default_training_cost_mm"], r["training_cost_mm"]) == pytest.approx(
        training, rel=5e-3)
    assert (r["heldout_default"]["rmse_norm_mm"], r["heldout_tuned"]["rmse_norm_mm"]) == (
        pytest.approx(heldout, rel=5e-3))
    assert r["heldout_rmse_cut_percent"] == pytest.approx(cut, abs=0.5), r
    assert (r["ellipse_default"]["rmse_norm_mm"], r["ellipse_tuned"]["rmse_norm_mm"]) == (
        pytest.approx(ellipse, rel=5e-3))
    assert gain_box.load_gains(r["gains_file"], robot=robot) == pytest.approx(r["gains"])


# -- the fast segment loop against the reference loop ----------------------------------------

@pytest.fixture(scope="module")
def tuning_env():
    import gymnasium as gym

    import falcon_twin.envs  # noqa: F401

    env = gym.make("FalconTwin/GainTuning-v0", segment_duration=0.4, segments=2).unwrapped
    yield env
    env.close()


@pytest.mark.parametrize("case", ["hand-tuned", "stiff", "soft leaves", "e-stop", "lead-in"])
def test_run_segment_equals_the_reference_loop(tuning_env, case):
    """run_segment's figures are run_segment_reference's, bit for bit, on stable runs, a run
    that leaves the reference, one the safety layer stops, and with a lead-in left out."""
    from dataclasses import replace

    from falcon_twin.envs.gain_tuning_v0 import run_segment, run_segment_reference

    env = tuning_env
    gains = {"hand-tuned": gain_box.hand_tuned(), "stiff": {"kp": 20000.0, "ki": 1e5, "kd": 0.2},
             "soft leaves": {"kp": 20.0, "ki": 10.0, "kd": 0.2}}.get(case, gain_box.hand_tuned())
    config = env.safety_config
    if case == "e-stop":  # a joint speed limit the hand-tuned moves exceed
        config = replace(config, joint_velocity_limit=0.1, estop_velocity=0.2)
    kw = dict(duration=0.4, skip=0.1 if case == "lead-in" else 0.0, force_limit=env.force_limit,
              max_error=0.004 if case == "soft leaves" else 0.05)
    for family, traj in env.segment_references(11):
        env.backend.home()
        fast = run_segment(env.backend, env.params, traj, gains, safety_config=config, **kw)
        env.backend.home()
        ref = run_segment_reference(env.backend, env.params, traj, gains,
                                    safety_config=config, **kw)
        assert fast.keys() == ref.keys()
        for k in fast:
            np.testing.assert_array_equal(fast[k], ref[k], err_msg=f"{family}: {k}")
        expected = {"e-stop": "emergency stop", "soft leaves": "left the reference"}.get(case)
        if expected:
            assert fast["unstable"] and expected in fast["reason"], fast
        else:
            assert not fast["unstable"], fast["reason"]


def test_segments_evaluated_apart_equal_the_episode(tuning_env):
    """segment_references + evaluate_segment (how the tuner's workers run segments) give the
    episode's own steps, whatever ran on the env before."""
    env = tuning_env
    a = gain_box.to_action(gain_box.hand_tuned()).astype(np.float32)
    env.reset(seed=5)
    steps = [env.step(a) for _ in range(env.segments)]
    other = gain_box.to_action({"kp": 3000.0, "ki": 500.0, "kd": 5.0}).astype(np.float32)
    refs = env.segment_references(5)
    for k in reversed(range(env.segments)):  # other order, other gains in between
        env.evaluate_segment(other, *refs[k])
        obs, reward, info = env.evaluate_segment(a, *refs[k])
        np.testing.assert_array_equal(obs, steps[k][0])
        assert reward == steps[k][1] and info["family"] == steps[k][4]["family"]


# -- the tuner: reproducible, and the same on a pool or a cluster ----------------------------

TINY = dict(segments=3, segment_duration=0.25, seed=1, maxfev=6, progress=False)


@pytest.fixture(scope="module")
def serial_tuning():
    from falcon_twin.experiments.tune import tune
    from falcon_twin.params import FalconParams

    return tune(FalconParams.preset("original"), **TINY)


def test_tune_reports_its_start_and_a_reproducible_best(serial_tuning):
    """The history starts at the hand-tuned gains; the reported best is the history's
    minimum and evaluating its gains again on the seed's segments gives its cost exactly."""
    import gymnasium as gym

    import falcon_twin.envs  # noqa: F401
    from falcon_twin.experiments.ellipse import default_cases

    res = serial_tuning
    assert res.evaluations == len(res.history) == TINY["maxfev"] - 1
    pid = [c for c in default_cases(("original",)) if c.label == "original PID"][0]
    assert res.history[0][0] == pytest.approx({"kp": pid.kp, "ki": pid.ki, "kd": pid.kd},
                                              rel=1e-6)  # the ellipse's PID case
    assert res.default_cost == res.history[0][1]
    costs = [c for _, c in res.history]
    assert res.cost == min(costs) and len(set(costs)) == len(costs)  # every point is new
    env = gym.make("FalconTwin/GainTuning-v0", segments=3, segment_duration=0.25)
    try:
        for gains, cost in (res.history[0], (res.gains, res.cost)):
            env.reset(seed=TINY["seed"])
            a = gain_box.to_action(gains).astype(np.float32)
            again = -sum(env.step(a)[1] for _ in range(3)) / 3
            assert again == pytest.approx(cost, rel=1e-6)  # gains round-trip through float32
    finally:
        env.close()


def test_tune_is_deterministic_for_a_seed(serial_tuning):
    from falcon_twin.experiments.tune import tune
    from falcon_twin.params import FalconParams

    again = tune(FalconParams.preset("original"), **{**TINY, "maxfev": 3})
    assert again.history == serial_tuning.history[:2]
    other = tune(FalconParams.preset("original"), **{**TINY, "maxfev": 2, "seed": 2})
    assert other.default_cost != serial_tuning.default_cost  # the seed picks the segments


def test_tune_on_two_worker_processes_equals_the_serial_run(serial_tuning):
    from falcon_twin.experiments.tune import tune
    from falcon_twin.params import FalconParams

    res = tune(FalconParams.preset("original"), workers=2, **TINY)
    assert res.history == serial_tuning.history
    assert res.gains == serial_tuning.gains and res.cost == serial_tuning.cost
    assert res.status == serial_tuning.status


@pytest.mark.parametrize("processes", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_tune_on_a_dask_cluster_equals_the_serial_run(serial_tuning, processes):
    """A LocalCluster of two workers: threads in this process (quick to start; each thread
    builds its own env, as the worker code keeps one per thread), or processes (the tasks
    and their arguments pickled, as on a remote cluster)."""
    from distributed import Client, LocalCluster

    from falcon_twin.experiments.tune import tune
    from falcon_twin.params import FalconParams

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=processes,
                           dashboard_address=None)
    client = Client(cluster)
    try:
        res = tune(FalconParams.preset("original"), executor=client.get_executor(pure=False),
                   **TINY)
    finally:
        client.close()
        cluster.close()
    assert res.history == serial_tuning.history
    assert res.gains == serial_tuning.gains and res.cost == serial_tuning.cost


def test_tune_rejects_bad_workers():
    from falcon_twin.experiments.tune import process_pool, tune
    from falcon_twin.params import FalconParams

    with pytest.raises(ValueError, match="workers must be a positive integer"):
        tune(FalconParams.preset("original"), workers=0, **TINY)
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        process_pool(-1)


@pytest.mark.slow
def test_bench_gain_tuning_runs_and_checks_identity(capsys):
    """Smoke test of benchmarks/bench_envs.py --gain-tuning on tiny settings (it cannot rot)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_envs.py"
    spec = importlib.util.spec_from_file_location("bench_envs", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    f = bench.gain_tuning_figures(("original",), evaluations=2, repeats=1, workers=2,
                                  segments=2, segment_duration=0.1)
    assert f["same_cost"] and f["identical"]
    assert all(f[k] > 0 for k in ("plain", "env", "tune_serial", "tune_pool", "tune_pool_all"))
    assert bench.print_gain_tuning(f, ("original",), 2, 0.1) == 0
    assert "identical to the serial runs: yes" in capsys.readouterr().out


def test_pool_workers_run_one_thread_each():
    import os

    import numba

    from falcon_twin.experiments.tune import process_pool

    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
    ours = {k: os.environ.get(k) for k in names}
    pool = process_pool(2)
    try:
        for var in names:
            assert pool.submit(os.getenv, var).result() == "1"
        assert pool.submit(numba.get_num_threads).result() == 1
    finally:
        pool.shutdown()
    assert {k: os.environ.get(k) for k in names} == ours  # this process's are left alone

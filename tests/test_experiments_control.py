"""Closed-loop runs on the simulator: the ellipse under the haptic PID on the optimized robot
(RMSE bound), the P-only lag the thesis saw and how PD/PID reduce it, the IGM position loop,
and the designed velocity loop against its prediction. Short runs: 0.5 ellipse turns."""

import dataclasses
import json

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.control.gains import HAND_TUNED
from falcon_twin.experiments import ellipse

#: Bound for the optimized robot under the haptic PID (Fig 18 with D and I), half a turn of the
#: Fig 19 ellipse after the 2 s lead-in, true platform position: RMSE below 0.15 mm on every
#: axis and lag below 3 ms. Measured 0.056 / 0.071 / 0.033 mm and 0.7 ms; the demo's full turn
#: publishes 0.05 / 0.06 / 0.03 mm and 1.3 ms (docs/control.md, guarded by tests/test_demo.py).
RMSE_BOUND_MM = 0.15
LAG_BOUND_S = 0.003


@pytest.fixture(scope="module")
def optimized_pid():
    p = FalconParams.preset("optimized")
    case = ellipse.Case("optimized PID", "optimized", **{k: HAND_TUNED[k]
                                                          for k in ("kp", "kd", "ki")})
    return ellipse.run_case(case, p, periods=0.5)


def test_optimized_robot_meets_rmse_bound(optimized_pid):
    log, m = optimized_pid
    assert not m["estopped"]
    for axis in "xyz":
        assert m["rmse_mm"][axis] < RMSE_BOUND_MM, (axis, m["rmse_mm"])
    assert abs(m["lag_mean_s"]) < LAG_BOUND_S
    # it really went round: the platform swept most of the 80 mm diameter in x
    x = log["platform_xyz"][:, 0] - log["centre"][:, 0]
    assert np.ptp(x) > 0.07


@pytest.mark.slow
def test_p_only_lags_and_d_i_reduce_it():
    """Thesis 6.2: P alone trails the reference; the I term removes most of the lag (the
    simulated lag comes from dry friction, which D cannot cancel) and the gravity sag."""
    p = FalconParams.preset("original")
    g = HAND_TUNED
    res = {}
    for case in (ellipse.Case("P", "original", g["kp"]),
                 ellipse.Case("PD", "original", g["kp"], kd=g["kd"]),
                 ellipse.Case("PID", "original", g["kp"], kd=g["kd"], ki=g["ki"])):
        res[case.label] = ellipse.run_case(case, p, periods=0.5)[1]
    # measured on half a turn: lag P 36.1, PD 34.9, PID 2.2 ms; mean z error P -9.8, PID
    # +0.010 mm (the demo's full turn publishes 38.7, 35.7 and 2.8 ms: docs/control.md)
    assert res["P"]["lag_mean_s"] > 0.030  # a visible delay with P only
    assert res["PD"]["lag_mean_s"] < 0.99 * res["P"]["lag_mean_s"]  # D: a little less
    assert res["PID"]["lag_mean_s"] < 0.12 * res["P"]["lag_mean_s"]  # I: most of it gone
    assert res["P"]["mean_error_mm"]["z"] < -8.0  # sag under gravity, no compensation
    assert abs(res["PID"]["mean_error_mm"]["z"]) < 0.1


def test_position_loop_tracks_the_ellipse():
    """Fig 20: IGM -> joint references -> velocity PI (designed) -> PWM, gravity feed-forward."""
    from falcon_twin import workspace
    from falcon_twin.control import (
        PositionLoop,
        SafetyConfig,
        SafetyLayer,
        VelocityLoop,
        default_fixture,
        run,
        thesis_ellipse,
        with_lead_in,
    )
    from falcon_twin.control.design import design_pid
    from falcon_twin.experiments.common import make_backend, quadrature_encoders

    p = quadrature_encoders(FalconParams.preset("original"))
    designs = design_pid(p)
    e = thesis_ellipse(p, periods=0.25)
    traj = with_lead_in(e, workspace.home_position(p), 1.0)
    loop = VelocityLoop(p, 1e-3, kp=[d.kp for d in designs], ki=[d.ki for d in designs])
    safety = SafetyLayer(p, SafetyConfig(fixture=default_fixture(p)))
    ctrl = PositionLoop(p, 1e-3, traj, velocity_loop=loop, safety=safety)
    with make_backend(p, "sim") as robot:
        log = run(robot, ctrl, traj.duration)
    t = log["time"] - log["time"][0]
    sel = t >= 1.0
    err = (log["platform_xyz"][sel] - log["x_ref"][sel]) * 1e3
    rmse = np.sqrt(np.mean(err**2, axis=0))
    assert np.all(rmse < 0.5), rmse
    assert not safety.estopped


def test_ellipse_experiment_writes_results(tmp_path):
    cases = [ellipse.Case("optimized P", "optimized", HAND_TUNED["kp"]),
             ellipse.Case("optimized PID single-channel", "optimized", HAND_TUNED["kp"],
                          encoders="preset", expected_failure=ellipse.SINGLE_CHANNEL_LIMIT)]
    m = ellipse.run_experiment(tmp_path, cases=cases, periods=0.25)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["cases"][0]["case"]["label"] == "optimized P"
    for name in ("fig19_tracking.png", "ellipse_xy.png", "optimized_P.csv.gz", "index.html"):
        assert (tmp_path / name).stat().st_size > 1000, name
    assert not list(tmp_path.glob("*.npz")) and not list(tmp_path.glob("*.csv"))  # logs once
    from falcon_twin.logs import RunLog

    log = RunLog.load(tmp_path / "optimized_P.csv")  # the old name finds the .csv.gz
    assert len(log) == m["cases"][0]["steps"]
    report = ellipse.format_report(m)
    assert "lag" in report and "FAILED at t = " in report and "(expected)" in report
    assert saved["status"] == "ok"  # the only failure was the expected one
    assert saved["cases"][0]["status"] == "ok" and saved["cases"][0]["encoder_mode"] == \
        "quadrature"
    single = saved["cases"][1]
    assert single["status"] == "failed" and single["encoder_mode"] == "single"
    assert "rmse_mm" not in single and "lag_mean_s" not in single


def test_single_channel_encoders_run_away_and_the_safety_layer_stops():
    """The thesis prototype's single-channel encoders count sagging motion in the commanded
    direction: the estimate runs off and the safety layer must stop the robot."""
    p = FalconParams.preset("optimized")
    assert not p.encoder_quadrature
    case = ellipse.Case("single", "optimized", **{k: HAND_TUNED[k]
                                                   for k in ("kp", "kd", "ki")},
                        encoders="preset")
    log, m = ellipse.run_case(case, p, periods=0.5)
    assert m["estopped"] and m["status"] == "failed"
    assert m["reason"].startswith("emergency stop: ")
    assert m["time_s"] < 1.0
    assert m["max_estimate_error_mm"] > 10.0
    assert "rmse_mm" not in m and "lag_mean_s" not in m  # no figures as if it had succeeded
    np.testing.assert_array_equal(log["applied"][-1], np.zeros(3))


def test_an_ellipse_that_e_stops_fails_and_the_cli_exits_non_zero(tmp_path, capsys):
    """Every case on the prototype's own single-channel encoders (the real SimBackend, gravity
    on): each run e-stops, the report says FAILED with reason and time and prints no RMSE,
    metrics.json records it, and the command exits 1."""
    from falcon_twin.cli import main

    rc = main(["ellipse", "--robot", "optimized", "--encoder", "robot", "--periods", "0.05",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 1
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["status"] == "failed" and len(saved["failed_cases"]) == 3
    for case in saved["cases"]:
        assert case["status"] == "failed" and case["time_s"] < 2.0
        assert case["reason"].startswith("emergency stop")
        assert "rmse_mm" not in case and case["encoder_mode"] == "single"
    lines = [ln for ln in out.splitlines() if ln.strip().startswith("optimized P")]
    assert len(lines) == 3 and all(" FAILED at t = " in ln for ln in lines), out
    assert "FAILED: optimized P, optimized PD, optimized PID" in out


def test_run_outcome_catches_a_lost_estimate_without_an_e_stop():
    """The check on the estimate against the plant's truth, on a real simulated run: the same
    run is ok at the default limit and failed at a limit tighter than its encoder resolution."""
    from falcon_twin.experiments.common import run_outcome

    p = FalconParams.preset("optimized")
    case = ellipse.Case("P", "optimized", HAND_TUNED["kp"])
    log, m = ellipse.run_case(case, p, periods=0.05)
    assert m["status"] == "ok" and m["max_estimate_error_mm"] < 1.0
    tight = run_outcome(log, estimate_limit=1e-5)
    assert tight["status"] == "failed" and tight["reason"].startswith("estimate lost: ")
    assert 0.0 <= tight["time_s"] < log["time"][-1] - log["time"][0] + 1e-9


def test_design_pid_on_single_channel_encoders_fails_and_exits_non_zero(tmp_path, capsys):
    """The velocity step on the prototype's own encoders under gravity (real SimBackend): the
    estimate runs off, the safety layer stops the run; no step figures are reported."""
    from falcon_twin.cli import main

    rc = main(["design-pid", "--encoder", "robot", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 1
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["status"] == "failed"
    for row in saved["joints"]:
        assert row["status"] == "failed" and row["reason"].startswith("emergency stop")
        assert "simulated" not in row
    assert out.count("FAILED at t = ") == 3


def test_the_demo_runs_the_prototype_encoders_with_the_direction_observer():
    """The demo's single-channel case: the original robot's PID on the prototype's own
    single-channel encoders, angles from the host's direction observer and the board's latch
    at rest 0 (half a turn; measured RMSE 0.16 / 0.69 / 0.15 mm, estimate within 1.08 mm; the
    demo's full turn, docs/control.md, is guarded by tests/test_demo.py); the same case with
    the latch alone e-stops."""
    case = [c for c in ellipse.default_cases() if c.observer]
    assert len(case) == 1 and case[0].encoders == "preset" and case[0].preset == "original"
    p = FalconParams.preset("original")
    _, m = ellipse.run_case(case[0], p, periods=0.5)
    assert m["status"] == "ok" and m["encoder_mode"] == "single", m
    assert max(m["rmse_mm"]["x"], m["rmse_mm"]["y"]) < 0.9, m["rmse_mm"]
    assert m["rmse_mm"]["z"] < 0.3, m["rmse_mm"]
    assert m["max_estimate_error_mm"] < 1.6
    latch = dataclasses.replace(case[0], observer=False)
    _, m = ellipse.run_case(latch, p, periods=0.5)
    assert m["status"] == "failed" and m["reason"].startswith("emergency stop")

"""compare: delay by cross-correlation, RMSE and maximum error, plots and report."""

import numpy as np
import pytest
import strict_json

from falcon_twin import FalconParams, kinematics
from falcon_twin.cli import main
from falcon_twin.control.gains import HAND_TUNED
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.twin.compare import compare, delay_between, write_report
from falcon_twin.twin.delay import estimate_delay
from falcon_twin.workspace import home_position

PARAMS = FalconParams.preset("original")


def _path(t):
    """A platform path around home with several frequencies (m)."""
    home = home_position(PARAMS)
    return home + np.stack([0.02 * np.sin(2.1 * t) + 0.005 * np.sin(9.0 * t),
                            0.02 * np.cos(1.3 * t), 0.01 * np.sin(3.7 * t + 0.4)], axis=-1)


def _log(path, t, theta1):
    with RunLogWriter(path, PARAMS, backend="sim") as log:
        for k in range(len(t)):
            log.append(time=t[k], mode="velocity", command=np.zeros(3), counts=np.zeros(3),
                       theta1=theta1[k], theta1_dot=np.zeros(3))
    return RunLog.load(path)


def test_delay_is_found_below_one_sample():
    rng = np.random.default_rng(1)
    dt = 0.002
    t = np.arange(0, 4, dt)
    for true in (0.0073, -0.0121, 0.0):
        x = np.stack([np.sin(3 * t), np.sin(5.3 * t + 1), np.cos(7 * t)], -1)
        y = np.stack([np.sin(3 * (t - true)), np.sin(5.3 * (t - true) + 1),
                      np.cos(7 * (t - true))], -1) + 1e-4 * rng.standard_normal(x.shape)
        est = delay_between(t, x, t, y, max_delay=0.05)
        assert est.delay == pytest.approx(true, abs=2e-4)
        assert est.confidence == 1.0 and not est.warnings


def test_bad_input_is_a_clear_error():
    t = np.arange(10.0)
    with pytest.raises(ValueError, match="increase strictly"):
        delay_between(t[::-1], t, t, t)
    with pytest.raises(ValueError, match="at least 4 samples"):
        delay_between(t[:2], t[:2], t, t)
    with pytest.raises(ValueError, match="max_delay must be positive"):
        delay_between(t, t, t, t, max_delay=0)
    with pytest.raises(ValueError, match="same shape"):
        estimate_delay(np.zeros((10, 2)), np.zeros((10, 3)), 0.01, max_delay=0.02)


def test_aligned_errors_and_report(tmp_path, capsys):
    dt = 0.002
    t = np.arange(0, 3, dt)
    th = kinematics.inverse(PARAMS, _path(t)).theta1
    delay = 0.0084
    th_late = kinematics.inverse(PARAMS, _path(t - delay)).theta1
    offset = np.array([0.0, 0.01, 0.0])  # rad on joint 2
    sim = _log(tmp_path / "sim.csv", t, th)
    real = _log(tmp_path / "real.csv", t, th_late + offset)
    r = compare(sim, real)
    assert r.delay == pytest.approx(delay, abs=3e-4)
    assert r.confidence == 1.0 and not r.warnings and r.clock == "absolute"
    assert r.rmse_xyz <= r.rmse_xyz_unaligned
    np.testing.assert_allclose(r.rmse_joint, offset, atol=2e-4)
    np.testing.assert_allclose(r.max_joint, offset, atol=5e-4)
    assert 0 < r.rmse_xyz < 0.003 and r.max_xyz >= r.rmse_xyz
    exact = compare(sim, _log(tmp_path / "same.csv", t, th))
    assert exact.delay == pytest.approx(0.0, abs=2e-5) and max(exact.rmse_joint) < 1e-5

    report = write_report(r, tmp_path / "out", sim_meta=sim.meta, real_meta=real.meta)
    page = report.read_text()
    assert page.count("data:image/png;base64,") == 2 and "8.4" in page
    assert (tmp_path / "out" / "joints.png").stat().st_size > 10_000
    assert strict_json.load(tmp_path / "out" / "compare.json")["delay"] == pytest.approx(r.delay)

    assert main(["compare", str(sim.path), str(real.path), "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr().out
    assert "positions' lag 8.4" in out and "confidence 100%" in out
    assert "pipeline delay" not in out  # no PWM commands in these logs
    assert (tmp_path / "cli" / "report.html").exists()


def _ellipse_like(t, lead_in=2.0):
    """Rest, a minimum-jerk lead-in to the start of a 40 mm circle, then the circle (m)."""
    u = np.clip(t / lead_in, 0, 1)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    tc = np.maximum(t - lead_in, 0.0)
    x = 0.04 * s * np.cos(0.5 * tc)
    y = 0.04 * s * np.sin(0.5 * tc)
    return np.stack([x, y, 0.0005 * np.sin(0.5 * tc)], -1)


def test_known_delay_despite_a_lead_in_transient_and_an_offset():
    """One signal trails the other by a known delay and also sags 10 mm on z during the lead-in
    (a controller without gravity compensation), with a constant offset: the delay is found,
    the sagging axis left out; at the old estimator's weak spots (the lead-in's velocity, an
    offset) nothing leaks in."""
    rng = np.random.default_rng(3)
    dt = 0.001
    t = np.arange(0.0, 9.0, dt)
    for true in (0.036, 0.0047, -0.012):
        a = _ellipse_like(t)
        b = _ellipse_like(t - true) + np.array([0.0005, -0.0003, 0.0])
        b[:, 2] -= 0.010 * (1 - np.exp(-np.maximum(t - 0.3, 0) / 0.2))  # the sag
        b += 2e-5 * rng.standard_normal(b.shape)  # encoder-like noise
        est = estimate_delay(a, b, dt, max_delay=0.2)
        assert est.delay == pytest.approx(true, abs=3e-4), est
        assert est.columns == [0, 1]
        assert est.confidence == 1.0


def test_estimate_reports_low_confidence_when_the_delay_changes():
    dt = 0.001
    t = np.arange(0.0, 9.0, dt)
    a = _ellipse_like(t)
    d = np.where(t < 4.5, 0.01, 0.06)  # the delay jumps half-way
    b = _ellipse_like(t - d)
    est = estimate_delay(a, b, dt, max_delay=0.2)
    assert est.confidence < 1.0 and any("changes along the run" in w for w in est.warnings)


def test_p_behind_pid_on_the_simulator(tmp_path, capsys):
    """Two real SimBackend ellipse runs, P and PID on the original robot (half a turn): the
    positions show P trailing PID by the difference of their lags behind the reference. The
    old estimator (joint velocities over the whole log, lead-in included) said -105 ms."""
    from falcon_twin.experiments import ellipse

    g = HAND_TUNED
    lags = {}
    for case in (ellipse.Case("P", "original", g["kp"]),
                 ellipse.Case("PID", "original", g["kp"], kd=g["kd"], ki=g["ki"])):
        _, m = ellipse.run_case(case, PARAMS, periods=0.5, log_path=tmp_path / f"{case.label}.csv")
        lags[case.label] = m["lag_s"]
    expect = [lags["P"][a] - lags["PID"][a] for a in "xy"]  # about 33 and 35 ms
    r = compare(RunLog.load(tmp_path / "PID.csv"), RunLog.load(tmp_path / "P.csv"))
    assert r.clock == "start"
    assert min(expect) - 3e-3 < r.delay < max(expect) + 3e-3, (r.delay, expect)
    assert r.rmse_xyz <= r.rmse_xyz_unaligned
    assert not any("larger" in w for w in r.warnings)
    # a wrong delay forced on the same logs: the alignment makes things worse, and says so
    bad = compare(RunLog.load(tmp_path / "PID.csv"), RunLog.load(tmp_path / "P.csv"),
                  delay=-0.105)
    assert any("makes the platform RMSE larger" in w for w in bad.warnings)


def test_logs_without_host_time_still_load(tmp_path):
    """Run logs written before the ``host_time`` column load, with it NaN."""
    t = np.arange(0, 0.02, 0.002)
    log = _log(tmp_path / "new.csv", t, np.zeros((len(t), 3)))
    assert np.all(np.isnan(log.host_time))
    lines = (tmp_path / "new.csv").read_text().splitlines()
    old = lines[:2] + [",".join(ln.split(",")[:-1]) for ln in lines[2:]]
    (tmp_path / "old.csv").write_text("\n".join(old) + "\n")
    back = RunLog.load(tmp_path / "old.csv")
    assert len(back) == len(t) and np.all(np.isnan(back.host_time))
    np.testing.assert_array_equal(back.time, log.time)

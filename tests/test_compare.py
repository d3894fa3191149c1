"""compare: delay by cross-correlation, RMSE and maximum error, plots and report."""

import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.cli import main
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.model import home_position
from falcon_twin.twin.compare import compare, estimate_delay, write_report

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
        assert estimate_delay(t, x, t, y, max_delay=0.05) == pytest.approx(true, abs=2e-4)


def test_bad_input_is_a_clear_error():
    t = np.arange(10.0)
    with pytest.raises(ValueError, match="increase strictly"):
        estimate_delay(t[::-1], t, t, t)
    with pytest.raises(ValueError, match="at least 4 samples"):
        estimate_delay(t[:2], t[:2], t, t)
    with pytest.raises(ValueError, match="max_delay must be positive"):
        estimate_delay(t, t, t, t, max_delay=0)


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
    np.testing.assert_allclose(r.rmse_joint, offset, atol=2e-4)
    np.testing.assert_allclose(r.max_joint, offset, atol=5e-4)
    assert 0 < r.rmse_xyz < 0.003 and r.max_xyz >= r.rmse_xyz
    exact = compare(sim, _log(tmp_path / "same.csv", t, th))
    assert exact.delay == pytest.approx(0.0, abs=2e-5) and max(exact.rmse_joint) < 1e-5

    report = write_report(r, tmp_path / "out", sim_meta=sim.meta, real_meta=real.meta)
    page = report.read_text()
    assert page.count("data:image/png;base64,") == 2 and "8.4" in page
    assert (tmp_path / "out" / "joints.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "compare.json").exists()

    assert main(["compare", str(sim.path), str(real.path), "--out", str(tmp_path / "cli")]) == 0
    out = capsys.readouterr().out
    assert "delay 8.4" in out and (tmp_path / "cli" / "report.html").exists()

"""System identification from a co-simulated excitation run (real firmware + MuJoCo plant)
with a deliberately perturbed plant: +40 % damping, +30 % dry friction, -20 % rotor inertia
and an 8 ms link delay."""

import json

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.cli import main
from falcon_twin.logs import RunLog
from falcon_twin.twin import sysid
from falcon_twin.twin.excite import episode_duties, run_excitation

NOMINAL = FalconParams.preset("original")
TRUTH = NOMINAL.replace(c_d=1.4 * NOMINAL.c_d, coulomb_friction=1.3 * NOMINAL.coulomb_friction,
                        I_m=0.8 * NOMINAL.I_m)
LINK_DELAY = 0.008


def test_firmware_duty_and_sensor_model():
    np.testing.assert_allclose(sysid.firmware_duty([0.0, 0.2, -0.2, 1.0, 1 / 255]),
                               [0.0, 52 / 256, -52 / 256, 1.0, 2 / 256])
    th = np.array([[0.0, 0, 0], [0.1, -0.1, 0], [0.05, -0.2, 0]])
    np.testing.assert_allclose(sysid.measured_angles(th, [1.0, 1.0, 1.0], False)[-1],
                               [1.15, 1.2, 1.0])  # total variation: one channel, dir +1
    np.testing.assert_allclose(sysid.measured_angles(th, [1.0, 1.0, 1.0], True)[-1],
                               [1.05, 0.8, 1.0])
    u = episode_duties(200, 0.005, np.random.default_rng(0), base=0.07, amplitude=0.04,
                       own=0.3)
    assert u.shape == (200, 3) and u.min() >= 0.0


def _pipeline_latency(log, history) -> float:
    """Measured command-to-plant delay (s) of the co-simulation: for every command change,
    from the start of the period the log assigns it to (the previous row's time) to the slice
    where the plant first received it."""
    ht = np.array([h[0] for h in history])
    hd = np.array([h[1] for h in history])
    t, cmd = log.time, log.command
    lat = []
    for k in range(1, len(t)):
        if np.allclose(cmd[k], cmd[k - 1]):
            continue
        want = sysid.firmware_duty(cmd[k])
        later = np.flatnonzero((ht >= t[k - 1]) & np.all(np.isclose(hd, want), axis=1))
        if later.size:
            lat.append(ht[later[0]] - t[k - 1])
    return float(np.median(lat))


@pytest.fixture(scope="module")
def cosimulated_log(tmp_path_factory):
    from falcon_twin.backends.hil import HilBackend, build_cosim

    try:
        build_cosim()
    except Exception as exc:
        pytest.fail(f"firmware/co-simulation build failed (make test installs the "
                    f"toolchain): {exc}")
    path = tmp_path_factory.mktemp("sysid") / "real.csv"
    robot = HilBackend(NOMINAL, plant_params=TRUTH, link_delay=LINK_DELAY, mode="pwm",
                       control_period=0.005)
    robot.cosim.record = True
    with robot:
        run_excitation(robot, path, seed=1, backend="hil")  # 16 common-mode episodes
        latency = _pipeline_latency(RunLog.load(path), robot.cosim.history)
    return RunLog.load(path), latency


@pytest.mark.slow
@pytest.mark.timeout(1200)  # 150-205 s measured at load 8-10; the default is 600 s
def test_sysid_recovers_the_perturbed_plant(cosimulated_log, tmp_path, capsys):
    log, latency = cosimulated_log
    # 8 ms link + telemetry transfer (the command follows the telemetry) + firmware tick
    assert LINK_DELAY < latency < LINK_DELAY + 0.007
    result = sysid.identify(log, max_iters=12)
    f = result.factors
    print("SYSID", f, result.delay, latency, result.rms_before, result.rms_after,
          result.extra["rejected"], result.extra["interval95"])
    # the 10 %, for all three (truth: 0.8, 1.4, 1.3 times the nominal)
    assert f["frictionloss"] == pytest.approx(1.3, rel=0.10)
    assert f["armature"] == pytest.approx(0.8, rel=0.10)
    assert f["damping"] == pytest.approx(1.4, rel=0.10)
    # The fitted delay is an effective one: at least the injected link delay, at most the
    # whole measured command-to-plant pipeline (+10 %).
    assert LINK_DELAY <= result.delay <= 1.1 * latency
    assert result.rms_after < result.rms_before / 3
    assert result.params.coulomb_friction == pytest.approx(f["frictionloss"]
                                                           * NOMINAL.coulomb_friction)
    # compare's RMSE of the open-loop replay: nominal drive vs identified
    summary = sysid.before_after(log, result, tmp_path / "out")
    assert summary["improvement"] >= 3.0
    report = sysid.write_report(result, tmp_path / "out", comparison=summary)
    assert FalconParams.load(tmp_path / "out" / "identified.toml") == result.params
    assert "link delay" in report.read_text()
    data = json.loads((tmp_path / "out" / "sysid.json").read_text())
    assert data["comparison"]["improvement"] == pytest.approx(summary["improvement"])
    from falcon_twin.experiments.sysid import write_sysid_index

    write_sysid_index(tmp_path / "out", result, summary)
    index = (tmp_path / "out" / "index.html").read_text()
    assert 'href="compare_after/report.html"' in index and "coulomb_friction" in index
    print("COMPARE", summary)


def test_sysid_rejects_a_velocity_log(tmp_path):
    from falcon_twin.logs import RunLogWriter

    path = tmp_path / "v.csv"
    with RunLogWriter(path, NOMINAL, backend="sim") as w:
        for k in range(20):
            w.append(time=0.01 * k, mode="velocity", command=[0.1, 0, 0], counts=[0, 0, 0],
                     theta1=[0, 0, 0], theta1_dot=[0, 0, 0])
    with pytest.raises(ValueError, match="needs PWM commands"):
        sysid.identify(RunLog.load(path))
    assert main(["sysid", str(path), "--out", str(tmp_path / "o")]) == 2


def test_delayed_command_is_averaged_over_the_step(tmp_path):
    from falcon_twin.logs import RunLogWriter

    path = tmp_path / "step.csv"
    with RunLogWriter(path, NOMINAL, backend="sim") as w:
        for k in range(20):  # rows every 5 ms; the command of row 4 is in force from 15 ms on
            w.append(time=0.005 * k, mode="pwm", command=[0.5 if k >= 4 else 0.0, 0, 0],
                     counts=[0, 0, 0], theta1=[0, 0, 0], theta1_dot=[0, 0, 0])
    log = RunLog.load(path)
    ep = sysid._Data(log, (0.0, 0.095), 0.001)
    u = ep.control_at(0.0025, 0.001)[:, 0]  # switch at 15 + 2.5 = 17.5 ms
    duty = sysid.firmware_duty(0.5)
    np.testing.assert_allclose(u[[16, 17, 18]], [0.0, 0.5 * duty, duty])
    np.testing.assert_allclose(ep.control_at([0.0, 0.001, 0.002], 0.001)[16], [duty, 0, 0])

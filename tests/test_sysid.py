"""System identification from a co-simulated excitation run (real firmware + MuJoCo plant)
with a deliberately perturbed plant: +40 % damping, +30 % dry friction, -20 % rotor inertia
and an 8 ms link delay."""


import numpy as np
import pytest
import strict_json
from repo_scripts import docs_figures, load

from falcon_twin import FalconParams
from falcon_twin.cli import main
from falcon_twin.logs import RunLog
from falcon_twin.twin import sysid
from falcon_twin.twin.excite import episode_duties

acceptance = load("experiments/sysid_acceptance.py")  # the acceptance run: one definition
NOMINAL, LINK_DELAY = acceptance.NOMINAL, acceptance.LINK_DELAY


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


@pytest.fixture(scope="module")
def cosimulated_log(tmp_path_factory):
    from falcon_twin.backends.hil import build_cosim

    try:
        build_cosim()
    except Exception as exc:
        pytest.fail(f"firmware/co-simulation build failed (make test installs the "
                    f"toolchain): {exc}")
    return acceptance.excite(tmp_path_factory.mktemp("sysid") / "real.csv")


@pytest.mark.slow
@pytest.mark.timeout(1200)  # 150-205 s measured at load 8-10; the default is 600 s
def test_sysid_recovers_the_perturbed_plant(cosimulated_log, tmp_path, capsys):
    log, latency = cosimulated_log
    # 8 ms link + telemetry transfer (the command follows the telemetry) + firmware tick
    assert LINK_DELAY < latency < LINK_DELAY + 0.007
    result, data = acceptance.identify(log, latency, tmp_path / "out")
    f = result.factors
    print("SYSID", f, result.delay, latency, result.rms_before, result.rms_after,
          result.extra["rejected"], result.extra["interval95"])
    # against the truth (0.8, 1.4, 1.3 times the nominal), near what docs/twin.md publishes
    # (friction -0.3 %, I_m -0.8 %, c_d +6.7 %: the damping is the least certain, -6.9 % to
    # +1.9 % over other seeds); the issue asked for 10 % on all three
    assert f["frictionloss"] == pytest.approx(1.3, rel=0.02)
    assert f["armature"] == pytest.approx(0.8, rel=0.03)
    assert f["damping"] == pytest.approx(1.4, rel=0.10)
    # The fitted delay is an effective one: at least the injected link delay, at most the
    # whole measured command-to-plant pipeline (+10 %).
    assert LINK_DELAY <= result.delay <= 1.1 * latency
    assert result.rms_after < min(result.rms_before / 3, 2e-3)  # published 1.35 mrad
    # the fit's rollouts (plain MuJoCo) are what the plant steps: no state past its
    # loop-projection gates (2.5e-6 m measured, gates 8e-6 m and 5e-6 m at a stop)
    loops = result.extra["loops"]
    assert loops["projected_steps"] == 0 and loops["loop_misfit_max_m"] < 5e-6
    assert loops["steps"] > 10_000
    assert result.params.coulomb_friction == pytest.approx(f["frictionloss"]
                                                           * NOMINAL.coulomb_friction)
    # compare's RMSE of the open-loop replay: nominal drive vs identified (published 64x;
    # 10.8x before compare aligned the runs by the one delay estimator, twin/delay.py)
    summary = data["comparison"]
    assert summary["improvement"] >= 30.0
    report = tmp_path / "out" / "report.md"
    assert FalconParams.load(tmp_path / "out" / "identified.toml") == result.params
    assert "link delay" in report.read_text()
    assert "no step passes it" in report.read_text()
    assert data["factors"] == pytest.approx(f) and data["truth"]["factors"]["damping"] == 1.4
    assert data["acceptance"]["pipeline_latency_ms"] == pytest.approx(latency * 1e3)
    # the run reproduces the table docs/twin.md publishes (scripts/docs_figures.py writes it
    # from experiments/sysid_acceptance.py's sysid.json): the factors to 2 %, the delay to
    # 1 ms, the replay's improvement to 20 %
    pub = _published_sysid()
    for kind in ("frictionloss", "armature", "damping"):
        assert f[kind] == pytest.approx(pub[kind], rel=0.02), (kind, f[kind], pub[kind])
    assert result.delay * 1e3 == pytest.approx(pub["delay_ms"], abs=1.0)
    assert summary["improvement"] == pytest.approx(pub["improvement"], rel=0.2)
    from falcon_twin.experiments.sysid import write_sysid_index

    write_sysid_index(tmp_path / "out", result, summary)
    index = (tmp_path / "out" / "index.html").read_text()
    assert 'href="compare_after/report.html"' in index and "coulomb_friction" in index
    print("COMPARE", summary)
    assert strict_json.load(tmp_path / "out" / "sysid.json")["factors"] == pytest.approx(f)


def _published_sysid() -> dict:
    """The figures of docs/twin.md's ``figures:sysid`` block (identified factors, delay in ms,
    the replay's improvement)."""
    rows = {r[0]: r for r in docs_figures.table_rows(docs_figures.published("sysid"))}
    out = {}
    for kind, name in docs_figures.SYSID_ROWS.items():
        out[kind] = float(rows[name][2].split()[0])
    out["delay_ms"] = float(rows["delay"][2].split()[0])
    out["improvement"] = float(rows["replay RMSE, nominal -> identified"][2]
                               .split("(")[1].split("x")[0])
    return out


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

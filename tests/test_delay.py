"""falcon_twin.twin.delay with known delays: a signal shifted by a whole number of samples plus
noise (estimate_delay, the ellipse's lag and compare's alignment), and a simulated closed-loop
run whose commands reach the plant a known number of periods late (command_delay, compare's
pipeline delay). Sub-sample delays and the lead-in/offset cases are in tests/test_compare.py."""

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import (
    HapticController,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.experiments.common import quadrature_encoders
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.twin.delay import command_delay, estimate_delay


@pytest.mark.parametrize("shift", [0, 1, 7, 23, -12])
def test_estimate_delay_finds_a_whole_sample_shift_in_noise(shift):
    """Three smooth random columns (sums of sinusoids), the second signal the first shifted by
    ``shift`` samples of 2 ms plus white noise of 1 % of the signal's RMS: the delay within a
    tenth of a sample, full confidence, no warning."""
    rng = np.random.default_rng(100 + shift)
    dt, n = 0.002, 3000
    t = np.arange(n + 100) * dt
    f = rng.uniform(0.3, 3.0, (3, 4))
    ph = rng.uniform(0, 2 * np.pi, (3, 4))
    x = np.stack([np.sin(2 * np.pi * f[c] * t[:, None] + ph[c]).sum(1) for c in range(3)], -1)
    a = x[50:50 + n]
    b = x[50 - shift:50 - shift + n].copy()  # b(t) = a(t - shift dt)
    b += 0.01 * np.sqrt(np.mean(b**2)) * rng.standard_normal(b.shape)
    est = estimate_delay(a, b, dt, max_delay=0.1)
    assert est.delay == pytest.approx(shift * dt, abs=0.1 * dt), est
    assert est.confidence == 1.0 and not est.warnings, est


def _late_run(path, late: int, dt: float = 1e-3, duration: float = 3.0) -> RunLog:
    """The ellipse's haptic PID (after a 0.5 s lead-in) on SimBackend, each command reaching
    the plant ``late`` periods after the controller decided it; the log records the commands
    as decided (what a host logs), so the pipeline delay is ``late * dt`` (the simulator's own
    is zero)."""
    p = quadrature_encoders(FalconParams.preset("original"))
    traj = with_lead_in(thesis_ellipse(p, periods=1.0), None, 0.5)
    ctrl = HapticController(p, dt, traj, kp=200.0, kd=20.0, ki=2000.0, force_limit=10.0,
                            safety=SafetyLayer(p, SafetyConfig(fixture=default_fixture(p))))
    sent = []
    with SimBackend(p, control_period=dt) as robot, RunLogWriter(path, p, backend="sim") as log:
        s = robot.home()
        ctrl.reset(s)
        for k in range(int(round(duration / dt))):
            sent.append(ctrl.update(s))
            if k >= late:
                robot.write(sent[k - late])
            s = robot.step()
            # the row's command: the one decided on the previous row (in force, as the host
            # sees it, during the period that ends at this row)
            log.append(time=s.time, mode="pwm", command=sent[k].value, counts=s.counts,
                       theta1=s.theta1, theta1_dot=s.theta1_dot, theta1_true=s.true_theta1,
                       xyz_true=s.platform_xyz)
    return RunLog.load(path)


@pytest.mark.parametrize("late", [3, 8])
def test_command_delay_finds_a_known_pipeline_delay(tmp_path, late):
    """The plant's angles (the truth method, as on the simulator and the co-simulation): the
    injected 3 and 8 ms within 1.2 ms (measured 2.8 and 7.2 ms: short, as against the
    co-simulation's records, docs/twin.md), every part of the run agreeing."""
    est = command_delay(_late_run(tmp_path / "late.csv", late), method="truth")
    assert est.method == "truth"
    assert est.delay == pytest.approx(late * 1e-3, abs=1.2e-3), est
    assert est.confidence == 1.0 and est.explained > 0.5, est

"""PID behaviour: proportional/integral action, saturation and anti-windup, derivative kick,
derivative filter, bumpless gain changes, input validation."""

import numpy as np
import pytest

from falcon_twin.control import PID

DT = 1e-3


def first_order_plant(u, y, tau=0.05, gain=1.0):
    """One Euler step of ``tau y' = gain u - y``."""
    return y + DT / tau * (gain * u - y)


def test_pure_proportional_and_integral_action():
    pid = PID(2.0, 10.0, 0.0, dt=DT, n=3)
    u = pid.update([1.0, 2.0, -1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(u, [2.0, 4.0, -2.0])  # integrator starts at 0
    u = pid.update([1.0, 2.0, -1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(u, 2.0 * np.array([1, 2, -1]) + 10.0 * DT * np.array([1, 2, -1]))


def test_output_limits_are_respected_and_flagged():
    pid = PID(100.0, dt=DT, n=3, output_limits=(-1.0, 0.5))
    u = pid.update([1.0, -1.0, 0.001], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(u, [0.5, -1.0, 0.1])
    np.testing.assert_array_equal(pid.saturated, [True, True, False])


@pytest.mark.parametrize("anti_windup", ["clamp", "backcalc"])
def test_anti_windup_limits_integrator_and_overshoot(anti_windup):
    """A setpoint the actuator cannot reach for a while: without anti-windup the integrator
    winds up far beyond the limit and the recovery overshoots; with it, it does not."""

    def simulate(mode):
        pid = PID(0.5, 20.0, dt=DT, n=1, output_limits=(-1.0, 1.0), anti_windup=mode)
        y = np.zeros(1)
        out = []
        for k in range(3000):
            r = 2.0 if k < 1500 else 0.5  # 2.0 unreachable (plant gain 1, |u| <= 1)
            u = pid.update(r, y)
            y = first_order_plant(u, y)
            out.append((y[0], pid.integral[0]))
        return np.array(out)

    wound = simulate("none")
    safe = simulate(anti_windup)
    # integrator after the unreachable phase
    assert wound[1499, 1] > 20.0
    assert abs(safe[1499, 1]) < 1.5
    # after the step down to 0.5: the wound-up loop stays saturated long, the safe one settles
    recovery = slice(1500, 1800)
    assert np.max(np.abs(wound[recovery, 0] - 0.5)) > 0.45
    tail = safe[2500:, 0]
    np.testing.assert_allclose(tail, 0.5, atol=0.01)
    assert safe[1700, 0] < wound[1700, 0]


def test_no_derivative_kick_on_setpoint_step():
    pid = PID(0.0, 0.0, 1.0, dt=DT, n=1, derivative_filter=0.0)
    pid.update(0.0, 0.0)
    u = pid.update(10.0, 0.0)  # setpoint step, measurement unchanged
    assert u[0] == 0.0
    u = pid.update(10.0, 0.001)  # measurement moves: derivative acts on it, with a minus sign
    np.testing.assert_allclose(u, [-1.0 * 0.001 / DT])


def test_derivative_on_error_does_kick():
    pid = PID(0.0, 0.0, 1.0, dt=DT, n=1, derivative_filter=0.0, derivative_on="error")
    pid.update(0.0, 0.0)
    u = pid.update(10.0, 0.0)
    np.testing.assert_allclose(u, [10.0 / DT])


def test_derivative_filter_is_first_order_low_pass():
    tf = 0.01
    pid = PID(0.0, 0.0, 1.0, dt=DT, n=1, derivative_filter=tf)
    pid.update(0.0, 0.0)
    slope = 2.0  # measurement ramp, derivative -2 after the filter settles
    out = [pid.update(0.0, slope * DT * k)[0] for k in range(1, 200)]
    a = tf / (tf + DT)
    np.testing.assert_allclose(out[0], -(1 - a) * slope)  # first filtered sample
    np.testing.assert_allclose(out[-1], -slope, rtol=1e-6)


def test_bumpless_gain_change():
    """After set_gains the output continues smoothly; the same change made by plain
    assignment jumps by more than 0.5 (checked here on a twin controller)."""

    def signals(k):
        t = k * DT
        return np.sin(t + np.arange(3)), 0.5 * np.sin(t - 0.1 + np.arange(3))

    pids = [PID([1.0, 2.0, 3.0], 5.0, [0.01, 0.02, 0.0], dt=DT, n=3) for _ in range(2)]
    for k in range(500):
        for pid in pids:
            pid.update(*signals(k))
    before = pids[0].unlimited_output().copy()
    new = {"kp": [4.0, 0.5, 1.0], "ki": [1.0, 20.0, 5.0], "kd": [0.05, 0.0, 0.1]}
    pids[0].set_gains(**new)
    np.testing.assert_allclose(pids[0].unlimited_output(), before, atol=1e-12)
    np.testing.assert_allclose(pids[0].kp, new["kp"])
    for key, value in new.items():  # the twin: gains assigned without bumpless transfer
        setattr(pids[1], key, np.asarray(value, dtype=float))
    u0 = pids[0].update(*signals(500))
    u1 = pids[1].update(*signals(500))
    assert np.max(np.abs(u0 - before)) < 0.05
    assert np.max(np.abs(u1 - before)) > 0.5


def test_gain_change_without_bumpless_would_jump():
    """The same change applied by assignment (not set_gains) moves the output: the test
    above is sensitive."""
    pid = PID(1.0, 5.0, dt=DT, n=1)
    for _ in range(20):
        pid.update(1.0, 0.0)
    before = pid.unlimited_output().copy()
    pid.kp = np.array([4.0])
    assert abs(pid.unlimited_output()[0] - before[0]) > 2.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kp": -1.0}, "kp"),
        ({"kp": [1.0, 2.0]}, "kp"),
        ({"kp": 1.0, "dt": 0.0}, "dt"),
        ({"kp": 1.0, "anti_windup": "sometimes"}, "anti_windup"),
        ({"kp": 1.0, "output_limits": (1.0, -1.0)}, "output_limits"),
        ({"kp": 1.0, "derivative_on": "setpoint"}, "derivative_on"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, match):
    kwargs = {"dt": DT, **kwargs}
    with pytest.raises(ValueError, match=match):
        PID(**kwargs)


def test_non_finite_measurement_rejected():
    pid = PID(1.0, dt=DT)
    with pytest.raises(ValueError, match="measurement"):
        pid.update(np.zeros(3), [0.0, np.nan, 0.0])

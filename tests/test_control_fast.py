"""The controllers' fast paths against their plain references, on recorded inputs.

The compiled kernels (:mod:`falcon_twin.control.kernels`) repeat the plain code's arithmetic;
each is compared with its reference on the same inputs, and the controllers' fast paths with
their plain paths (``fast=False``) period by period on the states of recorded closed-loop runs:
per-period outputs within 1e-9 (duties, N, m). Also: a fast run is deterministic, and the
experiments spread over processes give the serial run's results.
"""

import math

import numpy as np
import pytest

from falcon_twin import FalconParams, dynamics, kinematics, workspace
from falcon_twin.backends.base import Command
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import (
    PID,
    HapticController,
    SafetyConfig,
    SafetyLayer,
    VelocityEstimator,
    default_fixture,
    drive,
    kernels,
    run,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.control.trajectory import PeriodTable
from falcon_twin.experiments.common import quadrature_encoders
from falcon_twin.pointkin import PointKinematics
from falcon_twin.regions import Sphere

TOL = 1e-9
ORIGINAL = quadrature_encoders(FalconParams.preset("original"))


def _points(p, n, seed):
    """Random reachable points near the home position."""
    rng = np.random.default_rng(seed)
    home = workspace.home_position(p)
    pts = home + rng.uniform(-0.03, 0.03, (n, 3))
    return pts[workspace.usable(p, pts)]


@pytest.mark.parametrize("preset", ["original", "optimized"])
def test_kinematics_kernels_equal_pointkin(preset):
    p = FalconParams.preset(preset)
    kin, K = PointKinematics(p), kernels.pack_kinematics(p)
    for x in _points(p, 60, 1):
        ik = kin.inverse(x)
        th, A, B = np.empty(3), np.empty((3, 3)), np.empty(3)
        assert kernels.inverse(K, *x, th, A, B)
        np.testing.assert_allclose(th, ik.theta1, atol=1e-14)
        np.testing.assert_allclose(A, ik.A, atol=1e-14)
        np.testing.assert_allclose(B, ik.B, atol=1e-14)
        G = np.empty(3)
        assert kernels.gravity(K, x, np.array([0.0, 0.0, -9.81]), G)
        np.testing.assert_allclose(G, kin.gravity(x), rtol=1e-12, atol=1e-14)
        tilted = np.array([1.2, -0.7, -9.7])  # any direction, as model.build takes it
        assert kernels.gravity(K, x, tilted, G)
        np.testing.assert_allclose(G, kin.gravity(x, tilted), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(G, dynamics.gravity(p, xyz=x, gravity=tilted),
                                   rtol=1e-9, atol=1e-12)
        # forward geometry from a guess 2 mm away, as between two far-apart periods
        guess = x + np.array([0.002, -0.001, 0.0015])
        ref = kin.track(ik.theta1, guess)
        xyz, J = guess.copy(), np.zeros((3, 3))
        assert kernels.track(K, np.asarray(ik.theta1), xyz, J, 1e-12, 8) == (ref is not None)
        if ref is not None:
            np.testing.assert_allclose(xyz, ref[0], atol=1e-13)
            np.testing.assert_allclose(J, ref[1], atol=1e-13)
    far = np.array([0.0, 0.0, 1.0])  # no leg closes there
    assert not kernels.inverse(K, *far, np.empty(3), np.empty((3, 3)), np.empty(3))
    xyz = workspace.home_position(p).copy()
    before = xyz.copy()
    assert not kernels.track(K, np.array([3.0, 3.0, 3.0]), xyz, np.zeros((3, 3)), 1e-12, 8)
    np.testing.assert_array_equal(xyz, before)  # a failure leaves the estimate alone


def test_estimator_kernel_equals_the_plain_estimator():
    rng = np.random.default_rng(2)
    counts = np.cumsum(rng.integers(-3, 4, (300, 3)), axis=0)
    a, b = VelocityEstimator(ORIGINAL, 1e-3), VelocityEstimator(ORIGINAL, 1e-3)
    for c in counts:
        w = a.update(c)
        kernels.estimator_update(b._history, b._meta, b.velocity, c,
                                 ORIGINAL.counts_per_radian, b.dt, b.tau)
        np.testing.assert_allclose(b.velocity, w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("anti_windup", ["clamp", "backcalc", "none"])
@pytest.mark.parametrize("derivative_on", ["measurement", "error"])
def test_pid_kernel_equals_the_plain_pid(anti_windup, derivative_on):
    rng = np.random.default_rng(3)
    kw = dict(dt=1e-3, output_limits=(-1.0, 2.0), anti_windup=anti_windup,
              derivative_on=derivative_on, setpoint_weight=0.7)
    a, b = PID([2.0, 3.0, 1.0], [5.0, 0.0, 8.0], [0.01, 0.02, 0.0], **kw), None
    b = PID([2.0, 3.0, 1.0], [5.0, 0.0, 8.0], [0.01, 0.02, 0.0], **kw)
    gains, modes = b.packed()
    out = np.empty(3)
    for _ in range(400):
        r, y, ff = rng.normal(size=3), rng.normal(size=3), 0.3 * rng.normal(size=3)
        u = a.update(r, y, feedforward=ff)
        kernels.pid_update(gains, b._state, modes, r, y, ff, out)
        np.testing.assert_allclose(out, u, atol=1e-12)
    np.testing.assert_allclose(b.integral, a.integral, atol=1e-12)
    np.testing.assert_array_equal(b.saturated, a.saturated)


def test_drive_and_safety_pass_through_equal_the_plain_layer():
    p = ORIGINAL
    D = kernels.pack_drive(p)
    fixture = default_fixture(p)
    rng = np.random.default_rng(4)
    for config in (SafetyConfig(fixture=fixture), SafetyConfig(), SafetyConfig(duty_limit=0.3)):
        layer = SafetyLayer(p, config)
        Z = kernels.pack_safety(layer)
        passes = 0
        for _ in range(400):
            tau = rng.normal(scale=0.6, size=3)
            w = rng.normal(scale=8.0, size=3)
            x = fixture.center + rng.normal(scale=0.6 * fixture.radius, size=3)
            duty = np.empty(3)
            kernels.torque_to_duty(D, tau, w, duty)
            np.testing.assert_allclose(duty, drive.torque_to_duty(p, tau, w), atol=1e-15)
            events = sum(layer.counts.values())
            out = layer.duty(duty, w, xyz=x, jacobian=kinematics.jacobian(p, xyz=x))
            if kernels.safety_passes(Z, D, duty, w, x, True):
                passes += 1
                np.testing.assert_array_equal(out, duty)
                assert sum(layer.counts.values()) == events
            layer.reset()
        assert 0 < passes < 400  # both outcomes were exercised


def test_period_table_equals_the_trajectory_and_defers_at_boundaries():
    traj = with_lead_in(thesis_ellipse(ORIGINAL), workspace.home_position(ORIGINAL), 0.5)
    table = PeriodTable(traj, 1e-3, block=256)
    t = np.cumsum(np.full(3000, 1e-3))  # a clock that adds up its periods, as a backend's
    deferred = 0
    for ti in t:
        hit = table.lookup(float(ti))
        if hit is None:
            deferred += 1
            continue
        x, v = traj(float(ti))
        np.testing.assert_allclose(hit[0], x, atol=1e-12)
        np.testing.assert_allclose(hit[1], v, atol=1e-12)
    assert deferred == 1  # the period at the end of the lead-in
    assert table.lookup(0.5e-3) is None  # off the grid


def _record(p, make, n, **backend):
    """States of a closed-loop run of the plain controller, ``n`` periods."""
    with SimBackend(p, control_period=1e-3, **backend) as robot:
        ctrl = make(False)
        state = robot.home()
        ctrl.reset(state)
        states = []
        for _ in range(n):
            states.append(state)
            robot.write(ctrl.update(state))
            state = robot.step()
    return states


def _compare(make, states):
    """Fast and plain controllers on the same states: the largest per-period differences."""
    a, b = make(False), make(True)
    a.reset(states[0])
    b.reset(states[0])
    worst = {"duty": 0.0}
    for s in states:
        ca, cb = a.update(s), b.update(s)
        worst["duty"] = max(worst["duty"], float(np.max(np.abs(ca.value - cb.value))))
        for k, v in a.telemetry.items():
            d = np.abs(np.asarray(v, dtype=float) - np.asarray(b.telemetry[k], dtype=float))
            worst[k] = max(worst.get(k, 0.0), float(np.nanmax(d)) if np.size(d) else 0.0)
    return a, b, worst


def _haptic(p, traj, safety_config, **kw):
    def make(fast):
        return HapticController(p, 1e-3, traj, kp=200.0, kd=20.0, ki=2000.0, fast=fast,
                                safety=SafetyLayer(p, safety_config), **kw)
    return make


@pytest.mark.parametrize("kw", [{}, {"gravity_compensation": True,
                                     "derivative_on": "measurement"}])
def test_haptic_fast_path_equals_plain_on_a_recorded_run(kw):
    p = ORIGINAL
    traj = with_lead_in(thesis_ellipse(p), None, 1.0)
    make = _haptic(p, traj, SafetyConfig(fixture=default_fixture(p)), **kw)
    states = _record(p, make, 2500)
    a, b, worst = _compare(make, states)
    assert b._log is not None and a._log is None  # the fast path ran, and the plain one
    assert max(worst.values()) < TOL, worst
    assert a.safety.counts == b.safety.counts


def test_haptic_fast_path_takes_states_of_other_array_types():
    """The fast path calls haptic_step through the compiled entry point of the run's first
    argument types; a state whose counts (int32) and angles (a strided view) are of other
    types goes through numba's dispatcher instead: the same commands and telemetry."""
    import dataclasses

    p = ORIGINAL
    traj = with_lead_in(thesis_ellipse(p), None, 1.0)
    make = _haptic(p, traj, SafetyConfig(fixture=default_fixture(p)))
    states = _record(p, make, 200)
    odd = []
    for k, s in enumerate(states):
        if k % 2:
            wide = np.empty(6)
            wide[::2] = s.theta1
            s = dataclasses.replace(s, counts=s.counts.astype(np.int32), theta1=wide[::2])
            assert not s.theta1.flags.c_contiguous
        odd.append(s)
    a, b = make(True), make(True)
    a.reset(states[0])
    b.reset(odd[0])
    for s, t in zip(states, odd, strict=True):
        np.testing.assert_array_equal(a.update(s).value, b.update(t).value)
        for k, v in a.telemetry.items():
            np.testing.assert_array_equal(v, b.telemetry[k])
    assert a._haptic_step is not None and b._haptic_step is not None  # entry points in use


@pytest.mark.parametrize("mode", ["clip", "refuse"])
def test_haptic_fast_path_hands_interventions_to_the_plain_layer(mode):
    """A small fixture the ellipse leaves: targets clipped (or refused), forces at the wall
    removed, the torque limit hit; the fast path asks the plain layer and reports the same
    events."""
    p = ORIGINAL
    home = workspace.home_position(p)
    traj = with_lead_in(thesis_ellipse(p), None, 0.5)
    cfg = SafetyConfig(fixture=Sphere(home, 0.012), torque_limit=0.15,
                       fixture_mode=mode)
    make = _haptic(p, traj, cfg)
    states = _record(p, make, 2500)
    a, b, worst = _compare(make, states)
    assert max(worst.values()) < TOL, worst
    assert a.safety.counts == b.safety.counts
    assert {"fixture_target", "torque"} <= set(b.safety.counts)


def test_haptic_fast_path_with_the_direction_observer():
    from falcon_twin.control import DirectionObserver

    p = FalconParams.preset("original")  # single-channel encoders
    traj = with_lead_in(thesis_ellipse(p), None, 1.0)
    fixture = SafetyConfig(fixture=default_fixture(p))

    def make(fast):
        return HapticController(p, 1e-3, traj, kp=200.0, kd=20.0, ki=2000.0, fast=fast,
                                safety=SafetyLayer(p, fixture), observer=DirectionObserver(p))

    states = _record(p, make, 1500, rest_time=0.0, direction_latch=True)
    _, b, worst = _compare(make, states)
    assert b._log is not None
    assert max(worst.values()) < TOL, worst


@pytest.mark.parametrize("mode", ["hold", "forbidden"])
def test_guidance_fast_path_equals_plain_on_a_recorded_run(mode):
    from falcon_twin.guidance.operator import PlatformForce, SimulatedOperator
    from falcon_twin.guidance.plan import twelve_core, validate_plan
    from falcon_twin.guidance.run import make_controller

    p = ORIGINAL
    plan = validate_plan(twelve_core(workspace.home_position(p)), p).subset(2)

    def make(fast):
        c = make_controller(p, 1e-3, plan, mode)
        c.fast = fast
        return c

    with SimBackend(p) as robot:  # the operator's push, recorded with the plain controller
        ctrl, hand = make(False), SimulatedOperator(plan.positions, np.random.default_rng(0))
        push = PlatformForce(robot)
        state = robot.home()
        ctrl.reset(state)
        hand.reset(state.time, state.platform_xyz)
        states, x_prev = [], None
        for _ in range(3000):
            states.append(state)
            robot.write(ctrl.update(state))
            x = state.platform_xyz
            v = np.zeros(3) if x_prev is None else (x - x_prev) / 1e-3
            x_prev = x
            push.apply(hand.update(state.time, x, v, 1e-3)[0])
            while ctrl.index < min(hand.index, len(plan)):
                ctrl.advance()
            state = robot.step()
    a, b = make(False), make(True)
    a.reset(states[0])
    b.reset(states[0])
    assert b._fast and not a._fast
    worst = 0.0
    for k, s in enumerate(states):
        worst = max(worst, float(np.max(np.abs(a.update(s).value - b.update(s).value))))
        for key in ("x_est", "force", "force_rendered", "tau"):
            worst = max(worst, float(np.max(np.abs(a.telemetry[key] - b.telemetry[key]))))
        assert a.telemetry["hold_engaged"] == b.telemetry["hold_engaged"]
        if k in (1000, 2000):  # the plan moves on at the same periods for both
            a.advance()
            b.advance()
    assert worst < TOL
    assert a.safety.counts == b.safety.counts


def test_a_fast_run_is_deterministic_and_records_what_the_plain_run_records():
    p = ORIGINAL
    traj = with_lead_in(thesis_ellipse(p), None, 0.5)
    make = _haptic(p, traj, SafetyConfig(fixture=default_fixture(p)))
    logs = []
    with SimBackend(p) as robot:
        for fast in (True, True, False):
            logs.append(run(robot, make(fast), 1.0))
    first, again, plain = logs
    assert set(first.data) == set(plain.data)
    for k in first.data:
        np.testing.assert_array_equal(first[k], again[k])  # same seed-free run: identical
        assert first[k].shape == plain[k].shape and first[k].dtype == plain[k].dtype
        np.testing.assert_allclose(first[k], plain[k], atol=1e-6)  # closed loop: PWM steps


def test_log_rows_written_in_one_format_call_equal_the_plain_formatting():
    from falcon_twin.logs import _fmt, _fmt_row

    rng = np.random.default_rng(5)
    specials = [-0.0, 0.0, math.nan, math.inf, -math.inf, 1e10, 123456789012345.0, 1e15,
                3.0, -7.0, 2, 0.1, 1e-300]  # (append makes every value a float or an int)
    for _ in range(3000):
        v = list(rng.normal(size=28) * 10.0 ** rng.integers(-12, 14, size=28))
        for j in rng.integers(0, 28, size=4):
            v[j] = specials[int(rng.integers(len(specials)))]
        v[1] = int(rng.integers(0, 2))
        assert _fmt_row(v) == ",".join(_fmt(x) for x in v)


def test_command_validation_still_refuses_bad_values():
    with pytest.raises(ValueError, match="finite"):
        Command.pwm([0.0, math.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        Command.pwm([0.0, 0.0])
    np.testing.assert_array_equal(Command.pwm([2.0, -3.0, 0.5]).clipped(1.0).value,
                                  [1.0, -1.0, 0.5])


def _without_wall_time(obj):
    if isinstance(obj, dict):
        return {k: _without_wall_time(v) for k, v in obj.items()
                if k not in ("wall_time_s", "folder")}
    if isinstance(obj, list):
        return [_without_wall_time(v) for v in obj]
    return obj


def test_ellipse_cases_over_two_processes_give_the_serial_results(tmp_path):
    from falcon_twin.experiments import ellipse

    cases = ellipse.default_cases(single_channel=False)[1:3]
    serial = ellipse.run_experiment(tmp_path / "a", cases=cases, periods=0.1, plot=False,
                                    workers=1)
    spread = ellipse.run_experiment(tmp_path / "b", cases=cases, periods=0.1, plot=False,
                                    workers=2)
    assert _without_wall_time(serial) == _without_wall_time(spread)
    assert [r["status"] for r in spread["cases"]] == ["ok", "ok"]


def test_guidance_runs_over_two_processes_give_the_serial_results(tmp_path):
    from falcon_twin.experiments.guidance import run_experiment

    kw = dict(robots=("original",), modes=("transparent", "guidance"), n_targets=2,
              plots=False, run_logs=False)
    serial = run_experiment(out=tmp_path / "a", workers=1, **kw)
    spread = run_experiment(out=tmp_path / "b", workers=2, **kw)
    assert _without_wall_time(serial) == _without_wall_time(spread)
    modes = spread["robots"]["original"]["modes"]
    assert modes["guidance"]["perforations"] == 2

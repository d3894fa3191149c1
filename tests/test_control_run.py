"""The one run loop (control.run): stop conditions, the per-period hook, the run log it is
given, OpenLoop's table, and the controller template's law hook."""

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import Controller, OpenLoop, SafetyConfig, SafetyLayer, run
from falcon_twin.control.controller import ESTOP
from falcon_twin.logs import RunLog, RunLogWriter

P = FalconParams.preset("original")
DT = 1e-3


@pytest.fixture(scope="module")
def robot():
    with SimBackend(P, control_period=DT, encoder="quadrature") as be:
        yield be


class Push(Controller):
    """A law-only controller: a constant duty on leg 0, through the template."""

    def __init__(self, duty=0.1, safety=None):
        super().__init__()
        self.params, self.dt = P, DT
        self.safety = safety or SafetyLayer(P)
        self.duty = duty
        self.seen = []

    def estimate(self, state):
        return np.asarray(state.theta1, dtype=float), np.asarray(state.theta1_dot, dtype=float)

    def law(self, t, state, angles, x, w):
        self.seen.append((t, x.copy()))
        self.telemetry = {"x_est": x, "t": np.asarray(t)}
        return np.array([self.duty, 0.0, 0.0]), w


def test_until_ends_the_run_with_its_reason_before_the_step(robot):
    calls = []

    def on_period(state, tel):
        calls.append(("period", state.time))

    def until(state, tel):
        calls.append(("until", state.time))
        return "far enough" if state.time >= 0.0095 else None

    ctrl = Push()
    log = run(robot, ctrl, 1.0, until=until, on_period=on_period)
    assert log.stop_reason == "far enough" and log.stopped_at is None
    assert len(log["time"]) == 11 and log["time"][-1] == pytest.approx(0.010)
    # on_period before until, once per period; the template's clock starts at reset
    assert [c[0] for c in calls[:4]] == ["period", "until", "period", "until"]
    assert [t for t, _ in ctrl.seen] == pytest.approx(log["time"] - log["time"][0])
    np.testing.assert_array_equal(log["t"], log["time"] - log["time"][0])
    np.testing.assert_array_equal(log["duty"][:, 0], np.full(11, 0.1))
    assert np.array_equal(robot.read().command.value, np.zeros(3))  # motors off at the end
    # True is a stop without a reason of its own; a full run has none
    assert run(robot, Push(), 0.5, until=lambda s, t: True).stop_reason == \
        "stop condition (until)"
    full = run(robot, Push(), 0.005)
    assert full.stop_reason is None and len(full["time"]) == 5


def test_an_emergency_stop_ends_the_run_unless_told_otherwise(robot):
    tight = SafetyConfig(joint_velocity_limit=0.05, estop_velocity=0.1)
    log = run(robot, Push(1.0, SafetyLayer(P, tight)), 1.0)
    assert log.stop_reason == ESTOP and log.stopped_at == log["time"][-1]
    n = len(log["time"])
    assert n < 1000
    on = run(robot, Push(1.0, SafetyLayer(P, tight)), 0.2, stop_on_estop=False)
    assert on.stop_reason is None and len(on["time"]) == 200
    # after the latch the template does no more work: zero duty, the law is not called
    ctrl = Push(1.0, SafetyLayer(P, tight))
    run(robot, ctrl, 0.2, stop_on_estop=False)
    assert len(ctrl.seen) < 200


def test_open_loop_plays_its_table_and_run_writes_the_given_log(robot, tmp_path):
    table = np.zeros((30, 3))
    table[5:20] = [0.2, -0.1, 0.05]
    path = tmp_path / "open.csv"
    with RunLogWriter(path, P, backend="sim") as writer:
        log = run(robot, OpenLoop(P, DT, table), 30 * DT, log=writer)
        assert not writer._file.closed  # the caller's writer: run leaves it open
    np.testing.assert_array_equal(log["duty"], table)
    np.testing.assert_array_equal(log["applied"], table)
    back = RunLog.load(path)
    assert len(back) == 30
    np.testing.assert_allclose(back.time, log["time"], rtol=0, atol=1e-12)  # 10 digits
    # a row's command is the one in force since the previous row
    np.testing.assert_array_equal(back.command[1:], table[:-1])
    with pytest.raises(ValueError, match="played all 30 rows"):
        run(robot, OpenLoop(P, DT, table), 40 * DT)
    assert np.array_equal(robot.read().command.value, np.zeros(3))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        OpenLoop(P, DT, np.zeros(3))
    with pytest.raises(ValueError, match="not both"):
        run(robot, Push(), 0.01, log_path=tmp_path / "a.csv", log=writer)


def test_a_controller_without_a_law_says_so(robot):
    class Empty(Controller):
        params, dt = P, DT
        safety = SafetyLayer(P)

    with pytest.raises(NotImplementedError, match="Empty implements neither law"):
        run(robot, Empty(), 0.01)


def test_run_records_what_the_backend_applied_where_it_clipped(robot):
    table = np.zeros((10, 3))
    table[3:6] = [1.5, -0.2, -2.0]
    log = run(robot, OpenLoop(P, DT, table), 10 * DT)
    np.testing.assert_array_equal(log["duty"], table)
    np.testing.assert_array_equal(log["applied"], np.clip(table, -1.0, 1.0))
    table[3:6] = 0.5  # nothing clipped: the applied record is a copy of the duty's
    log = run(robot, OpenLoop(P, DT, table), 10 * DT)
    np.testing.assert_array_equal(log["applied"], table)
    assert not np.shares_memory(log["applied"], log["duty"])


def test_a_state_built_from_one_dict_is_the_state(robot):
    """State._of takes the fields as one dict too (SimBackend's per-period read)."""
    import dataclasses

    from falcon_twin.backends.base import State

    s = robot.home()
    fields = {f.name: getattr(s, f.name) for f in dataclasses.fields(State)}
    assert repr(State._of(fields)) == repr(s) == repr(State(**fields))


def test_a_trusted_command_is_a_command():
    """Command._of (a fast path's command, its checks done by a kernel): the object the
    validated constructor builds, still frozen."""
    import dataclasses

    from falcon_twin.backends.base import Command

    v = np.array([0.1, -0.2, 0.3])
    a, b = Command._of("pwm", v), Command.pwm(v)
    assert type(a) is Command and repr(a) == repr(b) and a.value is v and a.mode == "pwm"
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.mode = "velocity"


def test_the_backends_fast_state_is_a_state(robot):
    """SimBackend reads through State._of (no per-field frozen setattr): the same object as the
    dataclass constructor builds, still frozen; a missing field is refused."""
    import dataclasses

    from falcon_twin.backends.base import State

    s = robot.home()
    fields = {f.name: getattr(s, f.name) for f in dataclasses.fields(State)}
    assert repr(State(**fields)) == repr(s) and type(s) is State
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.time = 1.0
    assert dataclasses.replace(s, time=2.0).time == 2.0
    fields.pop("extra")
    with pytest.raises(TypeError, match="all 10 fields"):
        State._of(**fields)

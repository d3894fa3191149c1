"""The direction observer for single-channel encoders (issue 12, section 2): on the simulator
with single-channel encoders, and on the co-simulation (the firmware ELF in simavr, MuJoCo plant
with gravity)."""

import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.backends.base import Command, State
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import (
    DirectionObserver,
    Dwell,
    HapticController,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    run,
)
from falcon_twin.control.direction_observer import applied_duty

PARAMS = FalconParams.preset("original")
PITCH = 1.0 / PARAMS.counts_per_radian  # rad at the joint per slot


def test_bad_arguments_are_value_errors():
    for kwargs, word in (({"slot_phase": 1.0}, "slot_phase"), ({"velocity_gain": 2.0},
                         "velocity_gain"), ({"substeps": 0}, "substeps"),
                         ({"refresh": 0.0}, "refresh")):
        with pytest.raises(ValueError, match=word):
            DirectionObserver(PARAMS, **kwargs)
    with pytest.raises(RuntimeError, match="reset"):
        DirectionObserver(PARAMS).update(State(0.0, np.zeros(3, int), np.zeros(3), np.zeros(3)))


def test_applied_duty_reads_the_board_output_through_analog_write():
    s = State(0.0, np.zeros(3, int), np.zeros(3), np.zeros(3), extra={"pwm": [0, 255, -127]})
    np.testing.assert_allclose(applied_duty(s), [0.0, 1.0, -128 / 256])
    s = State(0.0, np.zeros(3, int), np.zeros(3), np.zeros(3), command=Command.pwm([0.1] * 3))
    np.testing.assert_allclose(applied_duty(s), [0.1] * 3)


def test_a_back_driven_leg_is_counted_the_way_it_moves():
    """Too little duty to carry the arm: every leg sags while its command points up, so the
    board counts up; the observer counts the edges down, as the legs move."""
    obs = DirectionObserver(PARAMS)
    with SimBackend(PARAMS, encoder="single") as robot:
        state = robot.home()
        obs.reset(state)
        start = state.true_theta1
        for _ in range(150):
            robot.write(Command.pwm([0.02, 0.02, 0.02]))
            state = robot.step()
            obs.update(state)
    sag = state.true_theta1 - start
    assert np.all(sag < -40 * PITCH)  # it really sagged, by more than 40 slots
    assert np.all(state.counts > 0)  # counted up by the latched command direction
    assert np.all(obs.counts < 0)
    latch_error = np.abs(state.theta1 - state.true_theta1)
    obs_error = np.abs(obs.theta1 - state.true_theta1)
    assert np.all(latch_error > 80 * PITCH)
    assert np.all(obs_error < 3 * PITCH), obs_error / PITCH


def _hold(robot, observer, duration):
    """Haptic PID hold (the ellipse experiment's gains) at the pose of count zero."""
    state = robot.home()
    x0 = kinematics.forward(PARAMS, state.theta1 - state.counts * PITCH).xyz
    safety = SafetyLayer(PARAMS, SafetyConfig(fixture=default_fixture(PARAMS)))
    ctrl = HapticController(PARAMS, robot.control_period, Dwell(x0), kp=200.0, kd=20.0,
                            ki=2000.0, force_limit=10.0, safety=safety, observer=observer)
    log = run(robot, ctrl, duration, home=False)
    t = log["time"] - log["time"][0]
    est = np.linalg.norm(log["x_est"] - log["platform_xyz"], axis=1) * 1e3
    track = np.linalg.norm(log["platform_xyz"] - log["x_ref"], axis=1) * 1e3
    return safety, t, est, track


def test_hold_against_gravity_on_single_channel_simulator():
    """The board's direction latch alone loses the arm (it sags counted as rising); with the
    observer the estimate stays within a millimetre and the hold settles."""
    with SimBackend(PARAMS, encoder="single", control_period=0.002,
                    direction_latch=True) as robot:
        safety, t, est, track = _hold(robot, DirectionObserver(PARAMS), 1.5)
        assert not safety.estopped
        assert est.max() < 1.0
        assert track[t >= 1.0].max() < 2.0
        _, _, est_latch, _ = _hold(robot, None, 1.5)
    assert est_latch.max() > 50.0


def _cosim(rest_time):
    from falcon_twin.backends.emulator import board_params
    from falcon_twin.backends.hil import HilBackend

    p = board_params(PARAMS, "single")
    return HilBackend(p, mode="pwm", control_period=0.002, rest_time=rest_time), p


def test_hold_for_ten_seconds_on_the_cosimulation():
    """The docs' hold figure (experiments/observer.py): the single-channel firmware in
    simavr with the board's latch rest at 0 (a reversed command applied after one tick at
    zero), the observer on the host: the platform held for 10 s of board time against gravity,
    the estimate within 3 mm (docs: 0.6-2.3 mm: a leg creeping down inside the friction band
    while the model's net torque points up gets edges counted upward until its sensor switches);
    the fall the board's homing leaves (about 4 rad/s at the sensors) is caught within 8 mm
    (7.04) and the hold is within the 3 mm goal from 1 s on (0.7-2.4)."""
    robot, p = _cosim(0.0)
    with robot:
        safety, t, est, track = _hold(robot, DirectionObserver(p), 10.0)
    assert not safety.estopped
    assert t[-1] > 9.9
    assert est.max() < 3.0
    assert track[t >= 1.0].max() < 3.0
    # docs/control.md's rest-0 hold row (this run; deterministic for a firmware build):
    # estimate 0.87 mm, hold 7.06 / 5.30 / 0.65 mm, to 0.1 mm
    assert est.max() == pytest.approx(0.87, abs=0.1)
    assert track.max() == pytest.approx(7.06, abs=0.1)
    assert track[t >= 0.2].max() == pytest.approx(5.30, abs=0.1)
    assert track[t >= 1.0].max() == pytest.approx(0.65, abs=0.1)


@pytest.mark.slow
def test_ellipse_on_the_cosimulation():
    """The docs' ellipse figure: the Fig 19 ellipse under PID on the single build with the
    board's rest 0 and the observer, RMSE after the lead-in under 1.2 mm and the estimate
    within 3 mm; the published row (experiments/observer.py, 2026-12-17) to 0.05-0.1 mm."""
    from falcon_twin.control import thesis_ellipse, with_lead_in
    from falcon_twin.control.gains import FORCE_LIMIT
    from falcon_twin.control.gains import HAND_TUNED as GAINS
    from falcon_twin.experiments.ellipse import LEAD_IN

    robot, p = _cosim(0.0)
    safety = SafetyLayer(p, SafetyConfig(fixture=default_fixture(p)))
    with robot:
        robot.home()
        traj = with_lead_in(thesis_ellipse(p, periods=1.0), None, LEAD_IN)
        ctrl = HapticController(p, robot.control_period, traj, kp=GAINS["kp"], kd=GAINS["kd"],
                                ki=GAINS["ki"], force_limit=FORCE_LIMIT, safety=safety,
                                observer=DirectionObserver(p))
        log = run(robot, ctrl, traj.duration, home=False)
    assert not safety.estopped
    t = log["time"] - log["time"][0]
    est = np.linalg.norm(log["x_est"] - log["platform_xyz"], axis=1) * 1e3
    err = np.linalg.norm(log["platform_xyz"] - log["x_ref"], axis=1)[t >= LEAD_IN] * 1e3
    assert est.max() < 3.0
    assert np.sqrt(np.mean(err**2)) < 1.2
    # docs/control.md's rest-0 ellipse row: RMSE 0.78 / max 2.52 mm, estimate 1.65 mm
    assert np.sqrt(np.mean(err**2)) == pytest.approx(0.78, abs=0.05)
    assert err.max() == pytest.approx(2.52, abs=0.1)
    assert est.max() == pytest.approx(1.65, abs=0.1)


def published_observer_table() -> dict[tuple[str, str], str]:
    """docs/control.md's ``figures:observer`` block (experiments/observer.py's observer.json):
    (task, variant label) -> cell; ("estimate", label) -> the estimate column."""
    from repo_scripts import docs_figures

    body = docs_figures.published("observer")
    head = [ln for ln in body.splitlines() if ln.startswith("| run")][0]
    tasks = ["estimate"] + [c.split()[0].rstrip(",") for c in
                            [c.strip() for c in head.strip("|").split("|")][2:]]
    return {(task, row[0]): cell for row in docs_figures.table_rows(body)
            for task, cell in zip(tasks, row[1:], strict=True)}


#: the cells the two tests above reproduce (the rest-0 hold, and marked slow its ellipse)
_COVERED = {("hold", "single, observer, rest 0"), ("ellipse", "single, observer, rest 0")}


@pytest.mark.slow
@pytest.mark.parametrize("task, label", [
    (task, label) for task in ("hold", "ellipse", "guidance") for label in (
        "single, latch alone", "single, observer, rest 30 ms", "single, observer, rest 1 ms",
        "single, observer, rest 0", "quadrature") if (task, label) not in _COVERED],
    ids=lambda v: v)
def test_the_observer_tables_other_cells(task, label):
    """Each other cell of docs/control.md's observer table, run again (the co-simulation is
    deterministic for a firmware build): its figures within 5 % or 0.02 mm, or FAILED with the
    same reason within 0.05 s of the published instant; the estimate column (the larger of
    the hold's and the ellipse's, the ellipse's on every row published) likewise."""
    import re

    from falcon_twin.experiments.observer import VARIANTS, run_variant

    table = published_observer_table()
    _, encoder, observer, rest = next(v for v in VARIANTS if v[0] == label)
    r = run_variant(task, PARAMS, "hil", encoder, observer, rest, hold=10.0, periods=1.0)
    cell = table[task, label]
    if cell.startswith("FAILED"):
        m = re.match(r"FAILED at ([0-9.]+) s: (.*)", cell)
        assert "failed" in r, (cell, r)
        when = float(re.search(r"t = ([0-9.]+) s", r["failed"]).group(1))
        assert when == pytest.approx(float(m.group(1)), abs=0.05), (cell, r)
        assert r["failed"].split(":")[0].split(" at t = ")[0] == (
            m.group(2).split(":")[0]), (cell, r)
    else:
        assert "failed" not in r, (cell, r)
        want = [float(x) for x in re.findall(r"[0-9]+\.[0-9]+", cell)]
        got = {"hold": lambda: [r["track_max_mm"], r["track_after_0.2_mm"],
                                r["track_after_1_mm"]],
               "ellipse": lambda: [r["track_rmse_mm"], r["track_max_mm"]],
               "guidance": lambda: [r["target_mean_mm"], r["target_max_mm"]]}[task]()
        assert got == pytest.approx(want, rel=0.05, abs=0.02), (cell, r)
    if task in ("hold", "ellipse"):
        est = float(table["estimate", label])
        assert r["est_max_mm"] <= est * 1.05 + 0.02, (est, r)
        if task == "ellipse":
            assert r["est_max_mm"] == pytest.approx(est, rel=0.05, abs=0.02), (est, r)

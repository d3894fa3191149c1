"""The plant core: the compiled step against the plain Python reference on recorded duty
sequences, determinism, the PWM stage, set_pose, forces and divergence."""

from __future__ import annotations

import numpy as np
import pytest

from falcon_twin import kinematics, motor
from falcon_twin.backends import Command, SimBackend
from falcon_twin.encoder import QuadratureEncoder
from falcon_twin.model import names
from falcon_twin.params import FalconParams
from falcon_twin.plant import BoardVelocityLoop, DivergenceError, Plant, duty_to_pwm, pwm_duty
from falcon_twin.protocol import MODE_VELOCITY
from falcon_twin.workspace import home_position


def _duties(n, seed=0, hold=20, amp=0.4):
    """A recorded duty sequence: random levels held for ``hold`` periods, reversals
    included."""
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-amp, amp, (n // hold + 1, 3)), hold, axis=0)[:n]


def _run(plant, duties, nstep, force_at=None):
    rows = []
    for k, u in enumerate(duties):
        if force_at is not None and k == force_at:
            plant.apply_force([0.0, 0.0, 2.0])
        plant.write(u)
        rows.append(plant.step(nstep))
    return rows


@pytest.mark.parametrize(("preset", "encoder", "pwm", "nstep"), [
    ("novint", "auto", "analogWrite", 1),  # quadrature
    ("original", "single", "analogWrite", 2),
    ("optimized", "quadrature", "ideal", 5),
])
def test_fast_path_matches_the_reference(preset, encoder, pwm, nstep):
    p = FalconParams.preset(preset)
    duties = _duties(300)
    ref = _run(Plant(p, encoder=encoder, pwm=pwm, fast=False), duties, nstep, force_at=100)
    fast = _run(Plant(p, encoder=encoder, pwm=pwm, fast=True), duties, nstep, force_at=100)
    assert np.ptp([s.counts for s in ref], axis=0).min() > 50  # it moved, both ways
    for a, b in zip(ref, fast, strict=True):
        np.testing.assert_array_equal(a.counts, b.counts)
        assert a.time == b.time
        for field in ("duty", "theta1", "theta1_dot", "platform_xyz", "current"):
            np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=0, atol=1e-9)
        assert abs(a.loop_misfit - b.loop_misfit) < 1e-12
        assert abs(a.platform_rotation - b.platform_rotation) < 1e-12


def test_same_inputs_same_run():
    p = FalconParams.preset("original")
    a = _run(Plant(p), _duties(200, seed=3), 1)
    b = _run(Plant(p), _duties(200, seed=3), 1)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(np.concatenate([x.counts, x.theta1, x.platform_xyz]),
                                      np.concatenate([y.counts, y.theta1, y.platform_xyz]))


def test_an_encoder_of_its_own_takes_the_reference_path():
    class Shifted(QuadratureEncoder):
        def update(self, motor_angle, commanded_sign=None, time=0.0):
            return super().update(np.asarray(motor_angle) + self.pitch, commanded_sign, time)

    p = FalconParams.preset("novint")
    plant = Plant(p, encoder=Shifted(p.encoder_counts_per_turn))
    plant.write([0.3, 0.0, 0.0])
    s = plant.step(20)
    assert plant._kernel is None
    plain = Plant(p, encoder="quadrature")
    plain.write([0.3, 0.0, 0.0])
    assert s.counts[0] == plain.step(20).counts[0] + 1


def test_pwm_stage_is_the_boards():
    assert duty_to_pwm([0.25, -1.5, 0.002]).tolist() == [64, -255, 1]
    u = np.concatenate([np.linspace(-1.2, 1.2, 2001), (np.arange(-255, 256) + 0.5) / 255])
    board = Plant(FalconParams.preset("novint"), pwm="analogWrite")
    for chunk in u[: len(u) // 3 * 3].reshape(-1, 3):  # the fast scalar rounding of write()
        board.write(chunk)
        assert board.pwm_out == duty_to_pwm(chunk).tolist()
    np.testing.assert_allclose(pwm_duty([0, 1, 64, -128, 254, 255, -255]),
                               [0, 2 / 256, 65 / 256, -129 / 256, 1.0 - 1 / 256, 1, -1])
    p = FalconParams.preset("novint")
    board = Plant(p, pwm="analogWrite")
    np.testing.assert_allclose(board.write([0.25, -2.0, 0.0]), [65 / 256, -1.0, 0.0])
    np.testing.assert_allclose(board.write_pwm([10, -255, 0]), [11 / 256, -1.0, 0.0])
    with pytest.raises(ValueError, match="pwm"):
        board.write_pwm([0.5, 0, 0])
    with pytest.raises(ValueError, match="duty"):
        board.write([np.nan, 0, 0])
    ideal = Plant(p)
    np.testing.assert_allclose(ideal.write([0.25, -2.0, 0.0]), [0.25, -1.0, 0.0])
    s = ideal.step(1)  # the motor law at rest: the current at full duty is the limit
    np.testing.assert_allclose(s.current, motor.current(p, s.duty, s.theta1_dot), atol=1e-12)


def test_set_pose_and_truth():
    p = FalconParams.preset("original")
    plant = Plant(p, encoder="quadrature")
    s = plant.home()
    assert s.time == 0.0 and s.loop_misfit < 1e-12
    np.testing.assert_array_equal(s.counts, 0)
    target = home_position(p) + np.array([0.01, -0.02, 0.015])
    s = plant.set_pose(target)
    np.testing.assert_allclose(s.platform_xyz, target, atol=1e-12)
    ik = kinematics.inverse(p, target)
    np.testing.assert_allclose(s.theta1, ik.theta1, atol=1e-12)
    np.testing.assert_allclose(s.counts / p.counts_per_radian + plant.home_theta1, ik.theta1,
                               atol=0.5 / p.counts_per_radian)
    with pytest.raises(ValueError, match="mm"):
        plant.set_pose([0.0, 0.0, 1.0])


def test_force_moves_the_platform():
    p = FalconParams.preset("original")

    def rise(force):
        plant = Plant(p)
        plant.apply_force(force)
        return plant.step(100).platform_xyz[2]

    assert rise([0.0, 0.0, 3.0]) > rise([0.0, 0.0, 0.0]) + 1e-3
    with pytest.raises(ValueError, match="force"):
        Plant(p).apply_force([1.0, 2.0])


@pytest.mark.parametrize("fast", [False, True])
def test_divergence_raises(fast):
    plant = Plant(FalconParams.preset("original"), fast=fast)
    plant.step(1)
    plant.data.qvel[:] = 1e12  # blow the physics up
    with pytest.raises(DivergenceError, match="diverged"):
        plant.step(1)
    assert np.all(np.isfinite(plant.home().theta1))
    plant.data.qvel[:] = 1e12  # right after homing too
    with pytest.raises(DivergenceError, match="diverged"):
        plant.step(3)


def test_bad_arguments():
    p = FalconParams.preset("original")
    with pytest.raises(ValueError, match="pwm"):
        Plant(p, pwm="pdm")
    with pytest.raises(ValueError, match="encoder"):
        Plant(p, encoder="optical")
    with pytest.raises(ValueError, match="mass_model"):
        Plant(p, mass_model="heavy")
    with pytest.raises(ValueError, match="together"):
        Plant(p, model=Plant(p).model)


# -- SimBackend on the plant ---------------------------------------------------------------

def _states(fast, params, script, **kwargs):
    out = []
    with SimBackend(params, fast=fast, **kwargs) as sim:
        sim.home()
        for command in script:
            sim.write(command)
            out.append(sim.step())
    return out


@pytest.mark.parametrize(("preset", "kwargs"), [
    ("novint", {}),
    ("original", {"encoder": "single", "direction_latch": True, "control_period": 0.002}),
    ("optimized", {"pwm": "analogWrite", "velocity_window": 0.005}),
])
def test_simbackend_fast_path_matches_the_reference(preset, kwargs):
    p = FalconParams.preset(preset)
    script = [Command.pwm(u) for u in _duties(150, seed=1)]
    script += [Command.velocity([2.0, -1.0, 0.5])] * 40 + [Command.velocity([-2.0, 1.0, 0.0])] * 40
    ref, fast = (_states(f, p, script, **kwargs) for f in (False, True))
    for a, b in zip(ref, fast, strict=True):
        assert a.time == b.time and a.command.mode == b.command.mode
        np.testing.assert_array_equal(a.command.value, b.command.value)
        np.testing.assert_array_equal(a.counts, b.counts)
        for field in ("theta1", "theta1_dot", "true_theta1", "true_theta1_dot", "platform_xyz"):
            np.testing.assert_allclose(getattr(b, field), getattr(a, field), rtol=0, atol=1e-9)
        for key in ("duty", "current", "holding"):
            np.testing.assert_allclose(b.extra[key], a.extra[key], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("preset", "encoder"), [("original", "single"),
                                                 ("novint", "quadrature")])
def test_velocity_mode_is_the_boards_loop(preset, encoder):
    """SimBackend's velocity mode puts on the motors what the firmware's loop
    (BoardVelocityLoop, itself checked against the firmware's core) computes from the same
    counts: a tick every 2 ms, setpoints in counts/s, pwm through analogWrite, and on a
    single channel the held reversal."""
    p = FalconParams.preset(preset)
    setpoints = [[3.0, -2.0, 1.0]] * 120 + [[-3.0, 2.0, 0.0]] * 200
    with SimBackend(p, encoder=encoder, model_kwargs={"gravity": (0.0, 0.0, 0.0)}) as sim:
        s = sim.home()
        rows = []
        for v in setpoints:
            counts_before, t_before = s.counts, s.time
            sim.write(Command.velocity(v))
            s = sim.step()
            rows.append((t_before, counts_before, s.extra["duty"], s.extra["holding"]))
    board = BoardVelocityLoop(3, encoder=encoder)
    board.begin(0, np.zeros(3, np.int64))
    board.set_mode(MODE_VELOCITY, 0)
    ticks, held = 0, 0
    for v, (t, counts, duty, holding) in zip(setpoints, rows, strict=True):
        board.set_velocity(np.asarray(v) * p.counts_per_radian)
        ticks += board.poll(int(round(t * 1e6)), counts)
        np.testing.assert_array_equal(board.duty(), duty)
        np.testing.assert_array_equal(board.holding, holding)
        held += int(holding.any())
    assert ticks == (len(setpoints) - 1) // 2  # a tick every 2 ms (none at t = 0)
    assert (held > 5) == (encoder == "single")  # the reversal waited for rest
    assert abs(rows[119][1][0]) > 50  # the setpoint moved the motor


def test_velocity_mode_reaches_the_setpoint():
    p = FalconParams.preset("novint")  # quadrature
    with SimBackend(p, model_kwargs={"gravity": (0.0, 0.0, 0.0)}) as sim:
        sim.write(Command.velocity([1.5, -1.0, 0.5]))
        rates = [sim.step().true_theta1_dot for _ in range(400)]
    np.testing.assert_allclose(np.mean(rates[-100:], axis=0), [1.5, -1.0, 0.5], atol=0.1)


@pytest.mark.parametrize("fast", [False, True])
def test_steps_are_mj_step_bit_for_bit(fast):
    """mj_step2 + mj_step1 per step (positions current, no extra mj_kinematics) gives the
    states of plain mj_step, with a force applied on the way (while the loops stay under the
    projection's gate; this drive reaches a stop at step 158 with a misfit between the stop
    gate and the gate, so the stop gate is set to the gate here)."""
    import mujoco

    from falcon_twin.plant.fast import LOOP_GATE

    p = FalconParams.preset("optimized")
    plant = Plant(p, fast=fast, loop_stop_gate=LOOP_GATE)
    m = plant.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
    for k, u in enumerate(_duties(200, seed=5)):
        if k == 80:
            plant.apply_force([0.0, 1.0, 2.0])
            d.xfrc_applied[plant.index.platform_body, :3] = [0.0, 1.0, 2.0]
        plant.write(u)
        d.ctrl[:] = u
        s = plant.step(1)
        mujoco.mj_step(m, d)
        np.testing.assert_array_equal(plant.data.qpos, d.qpos)
        np.testing.assert_array_equal(plant.data.qvel, d.qvel)
    mujoco.mj_kinematics(m, d)
    np.testing.assert_array_equal(plant.data.site_xpos, d.site_xpos)
    assert s.loop_misfit > 0.0
    assert plant.loop_projections == 0  # this run stays under the loop gate


def _slam(plant, steps=3000, seed=2):
    """Open-loop random PWM that slams the legs into their stops (+-15 % duty redrawn every
    50 ms, issue 15's drive); returns the largest loop misfit seen."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for u in np.repeat(rng.uniform(-0.15, 0.15, (steps // 50 + 1, 3)), 50, axis=0)[:steps]:
        plant.write(u)
        worst = max(worst, plant.step(1).loop_misfit)
    return worst


def _numpy_projection(m, d, sites):
    """A plain numpy twin of falcon_twin.plant.fast.close_loops (same metric, same
    regularisation): the projected (qpos, qvel)."""
    import mujoco

    nv = m.nv
    J, r = [], []
    for s1, s2 in sites:
        j1, j2 = np.zeros((3, nv)), np.zeros((3, nv))
        mujoco.mj_jacSite(m, d, j1, None, int(s1))
        mujoco.mj_jacSite(m, d, j2, None, int(s2))
        J.append(j1 - j2)
        r.append(d.site_xpos[s1] - d.site_xpos[s2])
    J, r = np.vstack(J), np.concatenate(r)
    X = np.zeros_like(J)
    mujoco.mj_solveM(m, d, X, J)  # rows of J M^-1
    G = J @ X.T
    G += 1e-12 * np.trace(G) / len(G) * np.eye(len(G))
    lam = np.linalg.solve(G, np.stack([r, J @ d.qvel], axis=1))
    qpos = d.qpos.copy()
    mujoco.mj_integratePos(m, qpos, -(X.T @ lam[:, 0]), 1.0)
    return qpos, d.qvel - X.T @ lam[:, 1]


def test_close_loops_is_the_numpy_projection_and_closes_the_loops():
    """The compiled projection against a plain numpy twin (to 1e-9), on a state a stop
    impact left open by more than the gate; after it the loops close to < 1e-8 m and the
    velocities satisfy the loops' velocity constraint J v = 0."""
    import copy

    import mujoco

    from falcon_twin.plant import fast

    plant = Plant(FalconParams.preset("optimized"), loop_gate=None)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(2)
    for u in np.repeat(rng.uniform(-0.15, 0.15, (100, 3)), 50, axis=0):
        plant.write(u)
        if plant.step(1).loop_misfit > fast.LOOP_GATE:
            break
    else:
        pytest.fail("no step left the loops open by more than the gate")
    sites = plant.index.loop_sites
    qpos, qvel = _numpy_projection(m, d, sites)
    twin = copy.copy(d)
    limits = plant._gates[2:]  # the hinges' (lo, hi, margin)
    assert fast.close_loops(m._address, twin._address, twin.qpos, twin.qvel, twin.site_xpos,
                            plant._index, np.r_[1.0, 1.0, limits], 0) == 0  # under the gates
    np.testing.assert_array_equal(twin.qpos, d.qpos)
    assert fast.close_loops(m._address, twin._address, twin.qpos, twin.qvel, twin.site_xpos,
                            plant._index, np.r_[fast.LOOP_GATE, 1.0, limits], 0) == 1
    np.testing.assert_allclose(twin.qpos, qpos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(twin.qvel, qvel, rtol=0, atol=1e-9)
    assert fast.loop_misfit(twin.site_xpos, plant._index) < 1e-8  # mj_step1 ran on the result
    # the velocities lie in the loops' tangent space (of the state the step left): J v = 0
    jv = [np.zeros((3, m.nv)), np.zeros((3, m.nv))]
    for s1, s2 in sites:
        mujoco.mj_jacSite(m, d, jv[0], None, int(s1))
        mujoco.mj_jacSite(m, d, jv[1], None, int(s2))
        assert np.linalg.norm((jv[0] - jv[1]) @ twin.qvel) < 1e-9  # m/s


@pytest.mark.parametrize("fast", [False, True])
def test_the_loops_hold_under_slamming_pwm(fast):
    """Issue 15's goal under open-loop random PWM into the stops: the loops' largest misfit
    stays under the gate (8e-6 m < 1e-5 m) with the projection, and exceeds it without."""
    p = FalconParams.preset("optimized")
    on = Plant(p, fast=fast)
    assert _slam(on) <= 8e-6 and on.loop_projections > 0
    assert _slam(Plant(p, fast=fast, loop_gate=None)) > 1e-5


def test_projecting_fast_path_matches_the_reference():
    """Both paths project after the same steps through the same function: the same run."""
    p = FalconParams.preset("optimized")
    a, b = Plant(p, fast=False), Plant(p, fast=True)
    _slam(a, 1500)
    _slam(b, 1500)
    assert a.loop_projections == b.loop_projections > 0
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    np.testing.assert_array_equal(a.data.qvel, b.data.qvel)
    np.testing.assert_array_equal(a.counts, b.counts)


def test_the_stop_gate_applies_where_mujoco_has_a_joint_limit_row():
    """fast.at_a_stop is MuJoCo's joint-limit condition: true exactly in the steps whose
    constraint set has a joint-limit row; there a misfit over the stop gate projects, elsewhere
    only one over the gate (here both paths of slamming PWM on the optimized robot)."""
    import copy

    import mujoco

    from falcon_twin.plant import fast

    plant = Plant(FalconParams.preset("optimized"), loop_gate=None)
    m, d = plant.model, plant.data
    gates = np.r_[fast.LOOP_GATE, fast.LOOP_STOP_GATE, plant._gates[2:]]
    rng = np.random.default_rng(0)
    seen, between = {True: 0, False: 0}, {True: 0, False: 0}
    for u in np.repeat(rng.uniform(-0.15, 0.15, (40, 3)), 50, axis=0):
        plant.write(u)
        misfit = plant.step(1).loop_misfit
        row = bool(np.any(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT))
        assert fast.at_a_stop(d.qpos, plant._index, gates, 2) == row
        seen[row] += 1
        if fast.LOOP_STOP_GATE < misfit <= fast.LOOP_GATE:
            between[row] += 1
            twin = copy.copy(d)
            assert fast.close_loops(m._address, twin._address, twin.qpos, twin.qvel,
                                    twin.site_xpos, plant._index, gates, 0) == int(row)
    assert min(seen.values()) > 100  # steps at a stop and away from the stops both met
    assert min(between.values()) > 0  # and a misfit between the gates in both
    assert Plant(FalconParams.preset("original"), loop_gate=None).loop_stop_gate == np.inf


def test_loop_check_is_the_projections_test_on_a_state_stepped_elsewhere():
    """Plant.loop_check (what sysid runs on its rollouts' states) says a step ending in a
    state would be projected exactly when close_loops projects it, with the sample's misfit."""
    import copy

    from falcon_twin.plant import fast

    p = FalconParams.preset("optimized")
    free, gated = Plant(p, loop_gate=None), Plant(p)
    m, d = gated.model, gated.data
    rng = np.random.default_rng(0)
    crossed_seen = {True: 0, False: 0}
    for u in np.repeat(rng.uniform(-0.15, 0.15, (30, 3)), 50, axis=0):
        free.write(u)
        misfit = free.step(1).loop_misfit
        d.qpos[:] = free.data.qpos
        d.qvel[:] = free.data.qvel
        got, crossed = gated.loop_check()
        assert got == pytest.approx(misfit, rel=1e-12, abs=1e-15)
        twin = copy.copy(d)
        assert fast.close_loops(m._address, twin._address, twin.qpos, twin.qvel,
                                twin.site_xpos, gated._index, gated._gates, 0) == int(crossed)
        crossed_seen[crossed] += 1
    assert min(crossed_seen.values()) > 0
    assert free.loop_check()[1] is False  # no gate, nothing is projected


def test_a_negative_loop_gate_is_refused():
    with pytest.raises(ValueError, match="loop_gate must be >= 0 m or None, got -1e-06"):
        Plant(FalconParams.preset("original"), loop_gate=-1e-6)
    with pytest.raises(ValueError, match="loop_stop_gate must be >= 0 m, got -1e-06"):
        Plant(FalconParams.preset("original"), loop_stop_gate=-1e-6)


def test_the_published_slamming_projection_fraction(monkeypatch):
    """docs/benchmarks.md's bench-plant block: under benchmarks/bench_plant.py's slamming PWM
    (3000 periods from home) the loop projection fired on 0.1 % of the periods (3 of 3000)."""
    from repo_scripts import ROOT, load

    from falcon_twin.experiments.common import quadrature_encoders

    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    bench = load("benchmarks/bench_plant.py")
    plant = Plant(quadrature_encoders(FalconParams.preset("optimized")))
    for u in bench._slamming(3000):
        plant.write(u)
        plant.step(1)
    assert 0 < plant.loop_projections <= 9  # 0.1 % published: 3 of 3000

"""SimBackend: the Backend contract on MuJoCo, the motor model, the encoders, ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from falcon_twin import kinematics, motor
from falcon_twin.backends import Backend, BackendError, Command, NotConnectedError, SimBackend
from falcon_twin.encoder import (
    DirectionLatch,
    QuadratureEncoder,
    SingleChannelEncoder,
    make_encoder,
)
from falcon_twin.params import FalconParams
from falcon_twin.workspace import home_position


@pytest.fixture(scope="module")
def original():
    return FalconParams.preset("original")


def test_contract_lifecycle(original):
    sim = SimBackend(original)
    assert isinstance(sim, Backend)
    with pytest.raises(NotConnectedError):
        sim.read()
    with sim as robot:
        state = robot.home()
        assert state.time == 0.0
        np.testing.assert_array_equal(state.counts, 0)
        np.testing.assert_allclose(state.theta1, state.true_theta1, atol=1e-12)
        np.testing.assert_allclose(state.platform_xyz, home_position(original), atol=1e-12)
        assert state.extra["loop_misfit"] < 1e-12
    assert not sim.connected
    sim.close()  # twice is fine
    with pytest.raises(NotConnectedError):
        sim.step()


def test_bad_configuration_raises(original):
    with pytest.raises(ValueError, match="multiple"):
        SimBackend(original, timestep=0.001, control_period=0.0025)
    with pytest.raises(ValueError, match="encoder"):
        SimBackend(original, encoder="optical")
    with pytest.raises(ValueError, match="control_period"):
        SimBackend(original, control_period=0.0)
    with pytest.raises(ValueError, match="mass_model"):
        SimBackend(original, mass_model="heavy")


def test_divergence_raises_backend_error(original):
    with SimBackend(original) as sim:
        sim.step()
        sim.data.qvel[:] = 1e12  # blow the physics up
        with pytest.raises(BackendError, match="diverged"):
            sim.step()
        assert np.all(np.isfinite(sim.home().true_theta1))
        sim.data.qvel[:] = 1e12  # right after homing too
        with pytest.raises(BackendError, match="diverged"):
            sim.step()


def test_write_clips_and_step_advances_one_period(original):
    # no direction latch (the default), so the negative duty is applied at once
    with SimBackend(original, timestep=0.001, control_period=0.004, encoder="quadrature") as sim:
        applied = sim.write(Command.pwm([2.0, -3.0, 0.25]))
        np.testing.assert_allclose(applied.value, [1.0, -1.0, 0.25])
        state = sim.step()
        assert state.time == pytest.approx(0.004)
        assert state.command == applied
        np.testing.assert_allclose(state.extra["duty"], [1.0, -1.0, 0.25])
        fast = sim.write(Command.velocity([1e3, 0.0, 0.0]))
        assert fast.value[0] == pytest.approx(motor.no_load_speed(original))
        with pytest.raises(TypeError):
            sim.write([0.1, 0.2, 0.3])
    with SimBackend(original, encoder="quadrature", pwm="analogWrite") as sim:
        # the board's pwm, round(255 u), as the serial backend sends it
        assert sim.write(Command.pwm([0.25, 0, 0])).value[0] == 64 / 255
        # on the motor: analogWrite's 8-bit fast PWM, duty (k + 1) / 256
        assert sim.step().extra["duty"][0] == 65 / 256


def test_motor_current_limit_and_back_emf(original):
    """Full duty from rest: the current starts at the limit, the speed stays below no-load."""
    with SimBackend(original, encoder="quadrature") as sim:
        sim.write(Command.pwm([1.0, 1.0, 1.0]))
        first = sim.step()
        np.testing.assert_allclose(np.abs(first.extra["current"]), original.i_max)
        speeds = []
        for _ in range(60):
            s = sim.step()
            speeds.append(s.true_theta1_dot)
            assert np.all(np.abs(s.extra["current"]) <= original.i_max + 1e-12)
        assert np.max(np.abs(speeds)) < motor.no_load_speed(original)
        assert np.max(speeds) > 1.0  # it did move


def test_quadrature_angles_within_half_a_count(original):
    half = 0.5 / original.counts_per_radian
    with SimBackend(original, encoder="quadrature") as sim:
        rng = np.random.default_rng(0)
        for k in range(400):
            if k % 40 == 0:
                sim.write(Command.pwm(rng.uniform(-0.3, 0.3, 3)))
            s = sim.step()
            assert np.all(np.abs(s.theta1 - s.true_theta1) <= half + 1e-12)


def test_platform_truth_matches_forward_geometry(original):
    with SimBackend(original) as sim:
        sim.write(Command.pwm([0.05, -0.05, 0.02]))
        for _ in range(200):
            s = sim.step()
        fk = kinematics.forward(original, s.true_theta1, guess=home_position(original))
        np.testing.assert_allclose(s.platform_xyz, fk.xyz, atol=1e-4)


def test_velocity_mode_tracks_a_setpoint():
    params = FalconParams.preset("novint")  # quadrature encoder
    setpoint = np.array([0.8, 0.8, 0.8])  # the platform rises along the axis
    with SimBackend(params) as sim:
        sim.write(Command.velocity(setpoint))
        rates = [sim.step().true_theta1_dot for _ in range(300)]
    late = np.mean(rates[-100:], axis=0)
    np.testing.assert_allclose(late, setpoint, rtol=0.15)


def test_external_force_moves_the_platform(original):
    def rise(force):
        with SimBackend(original) as sim:
            sim.apply_force(force)
            for _ in range(100):
                s = sim.step()
            return s.platform_xyz[2]

    assert rise([0.0, 0.0, 3.0]) > rise([0.0, 0.0, 0.0]) + 1e-3
    with SimBackend(original) as sim, pytest.raises(ValueError, match="force"):
        sim.apply_force([1.0, 2.0])


def test_set_pose_places_the_robot(original):
    target = home_position(original) + np.array([0.01, -0.02, 0.015])
    with SimBackend(original, encoder="quadrature") as sim:
        s = sim.set_pose(target)
        np.testing.assert_allclose(s.platform_xyz, target, atol=1e-12)
        assert s.extra["loop_misfit"] < 1e-12
        ik = kinematics.inverse(original, target)
        np.testing.assert_allclose(s.true_theta1, ik.theta1, atol=1e-12)
        np.testing.assert_allclose(s.theta1, ik.theta1, atol=0.5 / original.counts_per_radian)


def test_probe_backend_runs():
    with SimBackend(FalconParams.preset("optimized"), probe=True) as sim:
        for _ in range(50):
            s = sim.step()
        assert sim.model.nv == 20
        assert s.extra["loop_misfit"] < 1e-5


# -- encoders ----------------------------------------------------------------------------

def test_quadrature_counts_follow_the_angle_both_ways():
    enc = QuadratureEncoder(1280, n=1)
    pitch = 2 * np.pi / 1280
    for angle in [0.0, 10.3 * pitch, -7.6 * pitch, 0.49 * pitch]:
        assert enc.update([angle], [0], 0.0)[0] == round(angle / pitch)


def _coast(enc, latch_time):
    """Forward for 0.1 s, then the command flips while the motor coasts forward 0.05 s before
    it stops and turns back; returns the counts and the true net count."""
    dt = 1e-4
    t = np.arange(0, 0.4, dt)
    speed = np.where(t < 0.1, 60.0, np.where(t < 0.15, 60.0 * (0.15 - t) / 0.05, 0.0))
    speed = np.where(t > 0.2, -40.0, speed)  # reversed after resting 50 ms
    angle = np.cumsum(speed) * dt
    sign = np.where(t < 0.1, 1, -1)
    for k in range(len(t)):
        enc.update([angle[k]], [sign[k]], t[k])
    return enc.counts[0], angle[-1] / enc.pitch


def test_single_channel_latches_direction_until_rest():
    latched = SingleChannelEncoder(320, n=1, rest_time=0.02)
    counts, true = _coast(latched, 0.02)
    assert abs(counts - true) <= 2
    naive = SingleChannelEncoder(320, n=1, rest_time=0.0)  # adopts the new sign at once
    counts_naive, _ = _coast(naive, 0.0)
    assert abs(counts_naive - true) > 20  # the coasting edges were counted backwards


def test_single_channel_one_edge_per_slot():
    enc = SingleChannelEncoder(320, n=1)
    turn = np.linspace(0, 2 * np.pi, 5000)
    for k, a in enumerate(turn):
        enc.update([a], [1], k * 1e-4)
    assert enc.counts[0] == 320


def test_encoder_arguments_are_checked():
    with pytest.raises(ValueError, match="counts_per_turn"):
        QuadratureEncoder(0)
    with pytest.raises(ValueError, match="encoder"):
        make_encoder("magnetic", 320)


def _reversal_count_error(params, **kwargs):
    """Drive all three motors up for 45 ms, then command the reverse for 300 ms (no gravity,
    so the motors coast to rest below their stops); returns the largest |counts - true| and the
    held periods."""
    with SimBackend(params, model_kwargs={"gravity": (0.0, 0.0, 0.0)}, **kwargs) as sim:
        sim.write(Command.pwm([0.2, 0.2, 0.2]))
        for _ in range(45):
            sim.step()
        sim.write(Command.pwm([-0.2, -0.2, -0.2]))
        errors, held = [], 0
        for _ in range(300):
            s = sim.step()
            errors.append(np.abs(s.theta1 - s.true_theta1) * params.counts_per_radian)
            held += int(s.extra["holding"][0])
            if s.extra["holding"][0]:
                assert np.all(s.extra["duty"] == 0.0)  # a waiting reversal is held at zero
        return np.max(errors), held


def test_firmware_direction_latch_keeps_single_channel_counts_right(original):
    err, held = _reversal_count_error(original, encoder="single", direction_latch=True)
    assert 30 < held < 300  # it waited for the coasting motor to rest, then reversed
    naive_encoder = SingleChannelEncoder(original.encoder_counts_per_turn, rest_time=0.0)
    err_naive, held_naive = _reversal_count_error(
        original, encoder=naive_encoder, direction_latch=False)
    assert held_naive == 0
    assert err < 20 < 100 < err_naive  # without the latch the coasting edges count backwards


def test_direction_latch_mirrors_the_firmware_rules():
    latch = DirectionLatch(n=1, rest_time=0.03)
    latch.reset([0], 0.0)
    assert latch.apply([0.5], [0], 0.0)[0] == 0.5  # same direction: passes
    assert latch.apply([-0.5], [5], 0.010)[0] == 0.0  # reversal while moving: held
    assert latch.holding[0]
    assert latch.apply([-0.5], [5], 0.030)[0] == 0.0  # no count for 20 ms only: still held
    out = latch.apply([-0.5], [5], 0.045)  # 35 ms without counts and 35 ms at zero output
    assert out[0] == -0.5 and latch.dir[0] == -1 and not latch.holding[0]

"""Co-simulation: the real firmware under simavr, in lockstep with the MuJoCo plant."""

import select
import subprocess
import sys

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.backends.base import Command
from falcon_twin.backends.hil import CoSimulation, HilBackend, build_cosim
from falcon_twin.backends.serial import SerialBackend
from falcon_twin.plant import Plant
from falcon_twin.twin.sysid import firmware_duty

PARAMS = FalconParams.preset("original")


def _toolchain():
    try:
        build_cosim()
    except Exception as exc:  # missing Debian packages: say which, never pass silently
        pytest.fail(f"firmware/co-simulation build failed (make test installs the toolchain): "
                    f"{exc}")


@pytest.fixture(scope="module", autouse=True)
def built():
    _toolchain()


def _wait_duty(robot, want, steps=10):
    for _ in range(steps):
        s = robot.step()
        if np.allclose(s.extra["plant_duty"], want):
            return s
    raise AssertionError(f"plant duty {s.extra['plant_duty']} never became {want}")


def test_plant_is_mujoco_driven_by_the_mcu_pins_in_lockstep():
    """Replaying the duties the MCU's pins held, slice by slice, on a lone plant of the model
    (MuJoCo's steps and the plant's loop projection, which this drive into the stops triggers)
    gives the co-simulated joint angles exactly: the plant is the model, driven by the
    firmware."""
    robot = HilBackend(PARAMS, mode="pwm", control_period=0.004)
    robot.cosim.record = True
    with robot:
        robot.home()
        for u in ([0.3, 0.2, 0.25], [0.0, 0.0, 0.0], [0.12, 0.5, 0.0]):
            for _ in range(15):
                robot.write(Command.pwm(u))
                robot.step()
        hist = robot.cosim.history
        assert robot.cosim.slices == len(hist) and len(hist) > 150
        times = np.array([h[0] for h in hist])
        np.testing.assert_allclose(np.diff(times), 0.001, atol=2e-6)  # 1 ms lockstep slices
    plant = Plant(PARAMS, encoder="quadrature", pwm="ideal", fast=False)
    worst = 0.0
    for _, duty, theta in hist:
        plant.write(duty)
        worst = max(worst, float(np.abs(plant.step(1).theta1 - theta).max()))
    assert worst == 0.0
    assert plant.loop_projections > 0
    assert any(np.abs(h[1]).max() > 0.4 for h in hist)  # the MCU really drove the motors


def _true_at(cosim, t):
    """Plant angles (3,) at emulated time ``t`` from the recorded slices."""
    times = np.array([h[0] + cosim.slice for h in cosim.history])
    theta = np.array([h[2] for h in cosim.history])
    return np.array([np.interp(t, times, theta[:, k]) for k in range(3)])


def test_pwm_pins_encoder_edges_homing_and_emulated_clock():
    robot = HilBackend(PARAMS, mode="pwm", control_period=0.004)
    robot.cosim.record = True
    with robot:
        assert robot.hello.n_motors == 3
        s = robot.home()
        assert s.extra["status_bits"] & 0x07 == 0x07  # all three homing sensors seen
        # homed at the sensors: counts zero there, within the 2 ms control tick that polls
        # them and the few counts the falling legs add (counted upward: one channel)
        assert np.all(np.abs(s.counts) < 10)
        np.testing.assert_allclose(_true_at(robot.cosim, s.time), robot.home_theta1,
                                   atol=0.02)
        for _ in range(150):  # motors off: gravity lays the legs on their lower stops
            robot.write(Command.pwm(np.zeros(3)))
            s = robot.step()
        np.testing.assert_allclose(s.true_theta1, PARAMS.theta1_range[0], atol=0.01)
        # PWM out of the timer registers, through analogWrite's (k + 1) / 256
        u = np.array([0.2, 0.35, 0.27])
        applied = robot.write(Command.pwm(u))
        t0, c0, th0 = s.time, s.counts.copy(), _true_at(robot.cosim, s.time)
        _wait_duty(robot, firmware_duty(applied.value))
        t_prev = robot.read().time
        for _ in range(8):
            robot.write(Command.pwm(u))
            s = robot.step()
            assert s.time == pytest.approx(t_prev + 0.004, abs=5e-4)  # firmware clock
            t_prev = s.time
        # lifting under a positive command: one count per encoder slot passed (the telemetry
        # stamps its time about 1 ms before it samples the counts)
        moved = (_true_at(robot.cosim, s.time + 0.001) - th0) * PARAMS.counts_per_radian
        assert np.all(moved > 20) and s.time > t0
        np.testing.assert_allclose(s.counts - c0, moved, atol=3)
        assert abs(robot.cosim.time - s.time) < 0.004  # plant and firmware in lockstep


@pytest.mark.parametrize("delay", [0.0, 0.02])
def test_link_delay(delay):
    with HilBackend(PARAMS, mode="pwm", control_period=0.004, link_delay=delay) as robot:
        robot.home()
        robot.write(Command.pwm([0.0, 0.0, 0.0]))
        for _ in range(10):
            robot.step()
        t_write = robot.cosim.time
        robot.write(Command.pwm([0.3, 0.3, 0.3]))
        while not np.allclose(robot.cosim.duty, firmware_duty(0.3)):
            robot.cosim.step()
        latency = robot.cosim.time - t_write
        assert delay <= latency < delay + 0.004  # + UART frame and one firmware tick


def test_bad_configuration_is_a_clear_error():
    with pytest.raises(ValueError, match="slice"):
        CoSimulation(PARAMS, time_slice=0.0015, timestep=0.001)
    with pytest.raises(ValueError, match="link_delay"):
        CoSimulation(PARAMS, link_delay=-1.0)
    with pytest.raises(ValueError, match="home_angles"):
        CoSimulation(PARAMS, home_angles=[0.0, 1.0])
    with pytest.raises(ValueError, match="sets 'transport' itself"):
        HilBackend(PARAMS, transport=object())


@pytest.mark.slow
def test_falcon_twin_hil_serves_the_firmware_on_a_pty():
    """`falcon-twin hil` at real time; the plain SerialBackend connects to its pty."""
    cli = "import sys; from falcon_twin.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", cli, "hil", "--duration", "20"],
                            stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 30)
        assert ready, "falcon-twin hil did not print its pty"
        line = proc.stdout.readline().split()
        assert line[0] == "PTY"
        # the longest watchdog: the served board runs at real time, and this test is not about
        # the PC's timing (a loaded machine stalls it for more than the default 0.1 s)
        with SerialBackend(line[1], PARAMS, mode="pwm", control_period=0.01, link_timeout=3.0,
                           hello_timeout=20.0, watchdog=0.5) as robot:
            s0, n0 = robot.read(), robot._telemetry_count
            for _ in range(20):
                s = robot.step()
            # a frame every 10 ms of firmware time (a step after a stall takes in several)
            frames = robot._telemetry_count - n0
            assert frames >= 20 and s.extra["rx_gaps"] == 0
            assert s.time - s0.time == pytest.approx(0.01 * frames, abs=0.0015)
    finally:
        proc.terminate()
        proc.wait(timeout=10)

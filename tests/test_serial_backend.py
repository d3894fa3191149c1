"""SerialBackend against the emulated board: the real firmware ELF running in simavr, its UART
on a pseudo-terminal, the plant (motors, encoders, homing sensors) in the emulator host.

Ground truth comes from the emulator (true encoder edges, applied duties, emulated time);
the watchdog is measured in firmware (emulated) time, never by the wall clock. The board waits
for a PC stalled by a loaded machine (tests/emulated.py ``PACED``) except where the PC's
silence is the subject (the watchdog tripping when the PC stalls) or the board must reset on
open like an Uno.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from emulated import PACED, TOLERANT

from falcon_twin import protocol as P
from falcon_twin.backends import Backend, Command
from falcon_twin.backends.emulator import HOST_LEAD, EmulatedBoard
from falcon_twin.backends.serial import (
    BoardRefusedError,
    LinkLostError,
    ProtocolVersionError,
    SerialBackend,
)
from falcon_twin.params import FalconParams

PARAMS = FalconParams()
CPR = PARAMS.counts_per_radian


@pytest.fixture
def board():
    """A fresh emulated board per test (starts in about 0.1 s), legs 0.2-0.4 rad above home;
    it waits for a PC stalled by a loaded machine (``PACED``)."""
    with EmulatedBoard(PARAMS, theta0=(0.3, 0.2, 0.4), **PACED) as b:
        yield b


@pytest.fixture
def realtime_board():
    """The same at plain real time: it runs on whatever the PC does."""
    with EmulatedBoard(PARAMS, theta0=(0.3, 0.2, 0.4)) as b:
        yield b


def true_counts(board: EmulatedBoard) -> np.ndarray:
    """Signed rising edges of each encoder since its homing sensor last switched on."""
    return np.array([m["edges"] - m["edges_at_home"] for m in board.state()["motors"]])


def true_edges(board: EmulatedBoard) -> np.ndarray:
    """Signed rising edges of each encoder since the emulator started."""
    return np.array([m["edges"] for m in board.state()["motors"]])


def at_rest(robot: SerialBackend, board: EmulatedBoard) -> tuple[np.ndarray, np.ndarray]:
    """Board counts and true edges, taken together once every motor is at rest."""
    for _ in range(100):
        if all(m["omega"] == 0.0 for m in board.state()["motors"]):
            break
        robot.step()
    else:
        pytest.fail("motors did not come to rest")
    return robot.step().counts, true_edges(board)


def pause(board: EmulatedBoard, seconds: float, robot: SerialBackend | None = None) -> None:
    """Wait until ``seconds`` of emulated (firmware) time have passed, reading what ``robot``
    receives meanwhile (a paced board waits for a PC that does not read)."""
    t0 = board.state()["t"]
    while board.state()["t"] - t0 < seconds:
        if robot is not None:
            robot.read()
        time.sleep(0.002)


def run(robot: SerialBackend, command: Command, steps: int):
    robot.write(command)
    states = [robot.step() for _ in range(steps)]
    return states


def run_for(robot: SerialBackend, command: Command, seconds: float):
    """``run`` for ``seconds`` of firmware time (telemetry time), however many frames a step
    takes in (after a stall, one step reads several)."""
    robot.write(command)
    states = [robot.step()]
    while states[-1].time - states[0].time < seconds:
        states.append(robot.step())
    return states


def stop_and_settle(robot: SerialBackend, board: EmulatedBoard, steps: int = 60):
    run(robot, Command.velocity([0.0, 0.0, 0.0]), steps)
    for _ in range(50):
        s = board.state()
        if all(m["omega"] == 0.0 for m in s["motors"]):
            break
        robot.step()
    else:
        pytest.fail(f"motors did not come to rest: {s['motors']}")
    return robot.step()


def test_hello_version_and_idle_board(board):
    with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
        assert robot.hello.protocol_version == P.VERSION
        assert robot.hello.firmware_version == f"{P.FW_MAJOR}.{P.FW_MINOR}.{P.FW_PATCH}"
        assert robot.hello.n_motors == 3
        s = robot.read()
        assert s.status == 0 and s.extra["mode"] == "idle"
        assert all(m["duty"] == 0.0 for m in board.state()["motors"])


def test_homing_zeroes_the_counts_at_the_sensors(board):
    before = board.state()
    with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
        s = robot.home()
        after = board.state()
        assert s.extra["status_bits"] & 0x07 == 0x07  # all three homed
        assert s.extra["mode"] == "idle"
        for m0, m in zip(before["motors"], after["motors"], strict=True):
            if m0["theta"] > 0:
                assert m["home"] == 1  # the plant stopped on its sensor
        s = robot.step()
        # counts are zero where the sensor switched; the board samples it every 2 ms
        np.testing.assert_allclose(s.counts, true_counts(board), atol=1)
        # the plant's angles are zero at its sensors; the backend's are home_theta1 there
        plant = np.array([m["theta"] for m in board.state()["motors"]])
        np.testing.assert_allclose(s.theta1 - robot.home_theta1, plant, atol=2.5 / CPR)


def test_pwm_mode_sets_the_duty_pins(board):
    with SerialBackend(board.port, PARAMS, mode="pwm", **TOLERANT) as robot:
        applied = robot.write(Command.pwm([0.2, -0.31, 0.5]))
        np.testing.assert_allclose(applied.value, np.round([51, -79, 128]) / 255)
        for _ in range(50):  # a reversal waits for rest: give it time
            s = robot.step()
        duty = np.array([m["duty"] for m in board.state()["motors"]])
        pwm = np.array([51, -79, 128])
        # fast PWM on the pins: duty (OCR + 1) / 256, the sign from the direction pin
        np.testing.assert_allclose(duty, np.sign(pwm) * (np.abs(pwm) + 1) / 256)
        np.testing.assert_array_equal(s.extra["pwm"], pwm)
        robot.write(Command.pwm([0.0, 0.0, 0.0]))
        robot.step()


def test_velocity_setpoints_reach_the_pwm_pins_and_the_loop_settles_within_5_percent(board):
    target = np.array([3.0, -2.0, 4.0])  # rad/s at the joint
    # The longest link watchdog: this test is about the loop, and a PC descheduled for
    # 0.1 s by a loaded machine would trip the default one (the board runs in real time).
    with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
        robot.home()
        robot.write(Command.velocity(target))
        # at least 1 s of firmware time to settle (a step waits for new telemetry; on a
        # loaded machine one step may span several telemetry periods, never fewer)
        t_settle = robot.step().time + 1.0
        while robot.step().time < t_settle:
            pass
        duty = np.array([m["duty"] for m in board.state()["motors"]])
        assert np.all(np.sign(duty) == np.sign(target)) and np.all(np.abs(duty) > 0.01)
        # true mean speed from the plant's edges over 0.5 s of emulated time: time and
        # edges from one snapshot each (two queries would be apart by the PC's wall time)
        s0 = board.state()
        t_end = robot.step().time + 0.5
        states = []
        while not states or states[-1].time < t_end:
            states.append(robot.step())
        s1 = board.state()
        e0, e1 = (np.array([m["edges"] - m["edges_at_home"] for m in s["motors"]])
                  for s in (s0, s1))
        speed = (e1 - e0) / CPR / (s1["t"] - s0["t"])
        np.testing.assert_allclose(speed, target, rtol=0.05)
        estimate = np.mean([s.theta1_dot for s in states], axis=0)  # the board's own estimate
        np.testing.assert_allclose(estimate, target, rtol=0.05)
        stop_and_settle(robot, board)


def test_counts_equal_the_true_edges_through_reversals(board):
    with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
        robot.home()
        # compare changes from a rest state on (the legs cross their sensors on the way)
        c0, e0 = at_rest(robot, board)
        # each for 0.4 s of firmware time (at least 1 rad/s: 0.4 rad, 250 counts), every leg
        # moving in every phase
        marks = [e0]
        for v in ([4.0, -3.0, 2.0], [-4.0, 3.0, -5.0], [2.0, 2.0, 6.0], [-1.0, -6.0, -2.0]):
            run_for(robot, Command.velocity(v), 0.4)
            marks.append(true_edges(board))
        assert np.all(np.abs(np.diff(marks, axis=0)) > 50), marks
        s = stop_and_settle(robot, board)
        truth = true_edges(board) - e0
        np.testing.assert_array_equal(s.counts - c0, truth)


@pytest.mark.slow
def test_no_count_lost_at_20_khz_edges_on_all_three_encoders(board):
    with SerialBackend(board.port, PARAMS, mode="pwm", **TOLERANT) as robot:
        robot.home()
        c0, e0 = at_rest(robot, board)
        # duty 0.42: about 20,700 rising edges/s each, above the 20 kHz the docs state and
        # below the rate where the three encoder interrupts starve the board's main loop
        # (near 25 kHz, firmware/README.md), where telemetry and setpoints start to be lost
        robot.write(Command.pwm([0.42, 0.42, 0.42]))
        for _ in range(50):  # spin up
            robot.step()
        s0 = board.state()
        for _ in range(100):
            robot.step()
        s1 = board.state()
        rates = np.array([(b["rising"] - a["rising"]) / (s1["t"] - s0["t"])
                          for a, b in zip(s0["motors"], s1["motors"], strict=True)])
        assert np.all(rates > 20000), f"rising edges per second {rates}"
        robot.write(Command.pwm([0.0, 0.0, 0.0]))
        for _ in range(300):
            robot.step()
            if all(m["omega"] == 0.0 for m in board.state()["motors"]):
                break
        s = robot.step()
        assert all(m["omega"] == 0.0 for m in board.state()["motors"])
        truth = true_edges(board) - e0
        assert np.all(truth > 20000)
        np.testing.assert_array_equal(s.counts - c0, truth)
        assert robot.counters().rx_errors == 0


def test_corrupt_and_truncated_frames_are_counted_and_never_executed(board):
    rng = np.random.default_rng(11)
    with SerialBackend(board.port, PARAMS, mode="pwm", **TOLERANT) as robot:
        robot.write(Command.pwm([0.0, 0.0, 0.0]))
        robot.step()
        c0 = robot.counters()
        good = P.encode(P.SetPwm((200, 200, 200)), 99)
        n_bad = 0
        for k in range(2, len(good)):  # a flipped bit anywhere after the sync bytes
            bad = bytearray(good)
            bad[k] ^= 1 << int(rng.integers(0, 8))
            robot.send_raw(bytes(bad))
            n_bad += 1
            pause(board, 0.03, robot)  # longer than the inter-byte timeout, firmware time
            robot.step()
        for cut in (3, 6, len(good) - 1):  # truncated frames
            robot.send_raw(good[:cut])
            n_bad += 1
            pause(board, 0.03, robot)
            robot.step()
        robot.send_raw(good[:8])  # truncated and followed at once by a good frame: resync
        n_bad += 1
        robot.step()
        assert all(m["duty"] == 0.0 for m in board.state()["motors"])
        c1 = robot.counters()
        errors = ((c1.crc_errors - c0.crc_errors) + (c1.length_errors - c0.length_errors)
                  + (c1.timeouts - c0.timeouts))
        assert errors == n_bad
        assert c1.timeouts - c0.timeouts >= 3
        # random bytes: dropped and counted, nothing executed, the link still works after
        for _ in range(20):
            robot.send_raw(rng.integers(0, 256, size=100, dtype=np.uint8).tobytes())
            robot.step()
            assert all(m["duty"] == 0.0 for m in board.state()["motors"])
        c2 = robot.counters()
        assert c2.dropped_bytes - c1.dropped_bytes > 1000
        assert c2.rejected == c0.rejected and robot.read().status == 0
        robot.write(Command.pwm([0.1, 0.1, 0.1]))
        robot.step()
        robot.step()
        assert all(m["duty"] > 0 for m in board.state()["motors"])
        robot.write(Command.pwm([0.0, 0.0, 0.0]))
        robot.step()


def test_link_drop_stops_the_motors_within_the_watchdog_and_reconnect_works(board):
    # The longest watchdog (0.5 s) and telemetry timeout of TOLERANT: a PC descheduled on a
    # loaded machine would trip shorter ones before the cut (the board runs in real time);
    # the bound is the same.
    watchdog = TOLERANT["watchdog"]
    robot = SerialBackend(board.port, PARAMS, **TOLERANT)
    robot.open()
    try:
        robot.home()
        run(robot, Command.velocity([3.0, 3.0, 3.0]), 50)
        assert all(m["duty"] != 0.0 for m in board.state()["motors"])
        board.link(False)
        with pytest.raises(LinkLostError, match="no telemetry"):
            for _ in range(100):
                robot.step()
        robot.close()
        pause(board, 2 * watchdog)  # firmware time: twice the watchdog since the cut
        s = board.state()
        assert s["pwm_zero_t"] > 0, "the motors were not stopped"
        # in firmware (emulated) time: last byte received -> all duties zero, at least the
        # watchdog (a setpoint's last byte feeds it) and at most one loop pass later
        latency = s["pwm_zero_t"] - s["rx_last_t"]
        assert watchdog <= latency <= watchdog + 0.004, latency
        # reconnect: the fault is reported, cleared, and the robot runs again
        board.link(True)
        robot.open()
        counters = robot.counters()
        assert counters.watchdog_trips >= 1
        robot.home()
        states = run(robot, Command.velocity([1.0, 1.0, 1.0]), 30)
        assert states[-1].status == 0
        assert all(m["duty"] > 0 for m in board.state()["motors"])
        stop_and_settle(robot, board)
    finally:
        board.link(True)
        robot.close()


def test_a_board_reset_mid_run_is_reported_and_reconnecting_rehomes(board):
    robot = SerialBackend(board.port, PARAMS, **TOLERANT)
    robot.open()
    try:
        robot.home()
        run(robot, Command.velocity([1.0, 1.0, 1.0]), 10)
        board.reset()
        with pytest.raises(LinkLostError, match="reset"):
            for _ in range(50):
                robot.step()
        robot.close()
        robot.open()
        assert robot.read().extra["status_bits"] & 0x07 == 0  # not homed after a reset
        robot.home()
        assert robot.read().extra["status_bits"] & 0x07 == 0x07
    finally:
        robot.close()


def test_watchdog_fault_raises_a_clear_error_when_the_pc_stalls(realtime_board):
    # at real time: the PC's silence is the subject (a paced board would wait for it)
    with SerialBackend(realtime_board.port, PARAMS, watchdog=0.05) as robot:
        # inside the raises block: a loaded machine may stall the test before the sleep too
        with pytest.raises(LinkLostError, match="watchdog tripped"):
            robot.write(Command.velocity([0.5, 0.5, 0.5]))
            robot.step()
            time.sleep(0.3)  # the PC stalls: no command for six watchdog periods
            for _ in range(20):
                robot.step()


def test_a_paced_board_waits_for_a_stalled_pc_and_goes_on_when_it_reads(board):
    """What makes the other tests robust on a loaded machine (``PACED``): the board stops its
    clock once a byte has waited unread for HOST_LEAD, so a PC stalled for six watchdog
    periods trips nothing; the real-time board trips (the test above)."""
    with SerialBackend(board.port, PARAMS, watchdog=0.05) as robot:  # telemetry every 10 ms
        robot.write(Command.velocity([0.5, 0.5, 0.5]))
        robot.step()
        t0 = board.state()["t"]
        time.sleep(0.3)  # the PC stalls: it neither reads nor sends
        s = board.state()
        # firmware time: to the next telemetry frame, then HOST_LEAD with it unread
        assert s["waiting"] == 1 and s["host_waits"] >= 1
        assert s["t"] - t0 <= 0.010 + HOST_LEAD + 0.005, s["t"] - t0
        states = [robot.step() for _ in range(20)]  # no LinkLostError: the watchdog held
        assert all(st.status == 0 for st in states)
        assert states[-1].time - states[0].time > 0.185  # and the board runs on (19 periods)
        assert board.state()["host_wait_s"] > 0.1  # wall seconds it waited
        robot.write(Command.velocity([0.0, 0.0, 0.0]))
        robot.step()
    with pytest.raises(ValueError, match="host_lead"):
        EmulatedBoard(PARAMS, host_lead=0.2)
    with pytest.raises(ValueError, match="reset_on_open"):
        EmulatedBoard(PARAMS, host_lead=HOST_LEAD, reset_on_open=True)


def test_open_fails_clearly_on_a_wrong_port():
    with pytest.raises(ConnectionError, match="cannot open serial port"):
        SerialBackend("/dev/does-not-exist", PARAMS).open()


class _FakeTransport:
    """A pyserial-like byte pipe answering HELLO_REQ with a hello of another version."""

    timeout = 0.01

    def __init__(self, version: int) -> None:
        self.version = version
        self.rx = bytearray()
        self.parser = P.FrameParser()

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def read(self, n: int = 1) -> bytes:
        out, self.rx[:] = bytes(self.rx[:n]), self.rx[n:]
        return out

    def write(self, data: bytes) -> int:
        for f in self.parser.feed(data):
            if f.type == P.MSG_HELLO_REQ:
                hello = P.Hello(self.version, 9, 9, 9, 3, 1, 2000, 100, 10, 30,
                                P.ENCODER_SINGLE, 320)
                self.rx += P.encode(hello, 0)
        return len(data)


def test_a_board_with_another_protocol_version_is_refused():
    robot = SerialBackend(transport=_FakeTransport(version=P.VERSION + 1), params=PARAMS)
    with pytest.raises(ProtocolVersionError, match="protocol version"):
        robot.open()
    assert not robot.connected


class _ScriptedBoard(_FakeTransport):
    """A pyserial-like board of this protocol version that ACKs every command at once, except
    the first ``drop`` SET_MODE frames (lost on the line), and sends a telemetry frame after
    each SET_CONFIG; ``on_send(message)`` is called for each frame the PC sends."""

    def __init__(self, drop: int = 0, on_send=None) -> None:
        super().__init__(P.VERSION)
        self.drop = drop
        self.on_send = on_send
        self.sent: list[P._Message] = []
        self.configured = False

    def write(self, data: bytes) -> int:
        for f in self.parser.feed(data):
            msg = P.decode(f)
            self.sent.append(msg)
            if self.on_send is not None:
                self.on_send(msg)
            if f.type == P.MSG_HELLO_REQ:
                self.rx += P.encode(P.Hello(P.VERSION, P.FW_MAJOR, P.FW_MINOR, P.FW_PATCH, 3, 1,
                                            2000, 100, 10, 30, P.ENCODER_SINGLE, 320), 0)
                continue
            if isinstance(msg, P.SetMode) and self.drop > 0:
                self.drop -= 1
                continue
            self.rx += P.encode(P.Ack(f.seq, f.type, P.ACK_OK), 0)
            self.configured |= isinstance(msg, P.SetConfig)
        return len(data)

    def read(self, n: int = 1) -> bytes:
        if not self.rx and self.configured:  # configured: telemetry whenever the PC reads
            self.rx += P.encode(P.Telemetry(0, (0, 0, 0), (0, 0, 0), 0, 0, 0, 0, 0), 0)
        return super().read(n)


def test_the_handshake_resends_a_lost_request_within_hello_timeout():
    board = _ScriptedBoard(drop=2)  # the first two SET_MODE frames get no ACK
    robot = SerialBackend(transport=board, params=PARAMS, link_timeout=0.05, hello_timeout=2.0)
    robot.open()
    assert robot.connected
    assert sum(isinstance(m, P.SetMode) for m in board.sent) == 3  # re-sent every 50 ms
    robot.close()
    # a board that never answers: the handshake gives up after hello_timeout, saying so
    board = _ScriptedBoard(drop=10**6)
    robot = SerialBackend(transport=board, params=PARAMS, link_timeout=0.05, hello_timeout=0.3)
    t0 = time.monotonic()
    with pytest.raises(LinkLostError, match=r"no ACK of SetMode .* within \d+ ms, sent \d+ times"):
        robot.open()
    assert 0.3 <= time.monotonic() - t0 < 2.0
    assert 4 <= sum(isinstance(m, P.SetMode) for m in board.sent) <= 8
    assert not robot.connected


class _StallingBoard(_ScriptedBoard):
    """The ACK of CLEAR_FAULTS comes while the PC is away: the PC's read after sending it
    finds nothing and takes 10 s of its clock (descheduled); the ACK is there for the look
    after the next one."""

    def __init__(self, now: list) -> None:
        super().__init__()
        self.now = now
        self.late = b""
        self.stage = 0  # 1: ACK held back, 2: the PC stalled, 3: the ACK can be seen

    def write(self, data: bytes) -> int:
        n0 = len(self.rx)
        n = super().write(data)
        if self.stage == 0 and isinstance(self.sent[-1], P.ClearFaults):
            self.late, self.rx[n0:] = bytes(self.rx[n0:]), b""
            self.stage = 1
        return n

    @property
    def in_waiting(self) -> int:
        if self.stage == 2:
            self.stage = 3
        elif self.stage == 3:
            self.rx += self.late
            self.stage = 4
        return len(self.rx)

    def read(self, n: int = 1) -> bytes:
        if self.stage == 1:
            self.now[0] += 10.0
            self.stage = 2
            return b""
        return super().read(n)


def test_an_answer_that_came_while_the_pc_was_descheduled_is_not_a_timeout():
    """A loaded machine stops this process past a wait's deadline; the answer that arrived
    meanwhile is read before a timeout is declared (it was: a lost link)."""
    now = [0.0]

    def clock():
        now[0] += 1e-3  # 1 ms a look at the clock: the PC's own time
        return now[0]

    board = _StallingBoard(now)
    robot = SerialBackend(transport=board, params=PARAMS, clock=clock, hello_timeout=5.0)
    robot.open()  # the ACK was there when the PC came back, past every deadline
    assert board.stage == 4
    assert sum(isinstance(m, P.ClearFaults) for m in board.sent) == 1  # answered, not re-sent
    robot.close()


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="control_period"):
        SerialBackend("/dev/null", control_period=0.01055)  # not a whole 0.1 ms
    with pytest.raises(ValueError, match="mode"):
        SerialBackend("/dev/null", mode="torque")
    with pytest.raises(ValueError, match="port or a transport"):
        SerialBackend()
    with pytest.raises(ValueError, match="watchdog"):
        SerialBackend("/dev/null", watchdog=0.001)


def test_refused_command_raises(board):
    with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
        with pytest.raises(BoardRefusedError, match="bad value"):
            robot._request(P.SetConfig(1, 10, 30))  # watchdog below the firmware's 10 ms


def move_joints(robot: Backend, offset, duration: float, gain: float = 4.0, vmax: float = 1.0):
    """A small controller that knows only the Backend interface: home, then a joint-space
    P loop sending velocity setpoints to the on-board loops until ``duration`` has passed."""
    s = robot.home()
    target = s.theta1 + np.asarray(offset, dtype=float)
    states = []
    for _ in range(int(round(duration / robot.control_period))):
        robot.write(Command.velocity(np.clip(gain * (target - s.theta1), -vmax, vmax)))
        s = robot.step()
        states.append(s)
    robot.write(Command.velocity(np.zeros(3)))
    robot.step()
    return target, states


def test_one_controller_unchanged_drives_sim_and_serial_backends(board):
    from falcon_twin.backends import SimBackend

    offset = [0.15, -0.1, 0.05]
    # The simulated robot has gravity, the emulated plant has none: with a single-channel
    # encoder a gravity-driven motion is counted in the latched direction (thesis 5.4), so
    # the simulator counts in quadrature here.
    with SimBackend(PARAMS, control_period=0.005, encoder="quadrature") as sim:
        sim_target, sim_states = move_joints(sim, offset, 2.0)
        home = sim.home_theta1.copy()
        true_final = sim_states[-1].true_theta1
    with SerialBackend(board.port, PARAMS, control_period=0.005, **TOLERANT) as robot:
        np.testing.assert_allclose(robot.home_theta1, home)  # both home to the model's pose
        ser_target, ser_states = move_joints(robot, offset, 2.0)
    np.testing.assert_allclose(sim_target, ser_target, atol=3 / CPR)  # same start (homed)
    for target, states in ((sim_target, sim_states), (ser_target, ser_states)):
        assert states[-1].status == 0
        np.testing.assert_allclose(states[-1].theta1, target, atol=0.01)
    np.testing.assert_allclose(true_final, sim_target, atol=0.01)
    # the emulated plant really is there: its angles (zero at the sensors) plus the home pose
    plant = np.array([m["theta"] for m in board.state()["motors"]])
    np.testing.assert_allclose(plant + home, ser_states[-1].theta1, atol=3 / CPR)


def test_the_hardware_watchdog_resets_a_hung_board():
    # the test build of the same firmware understands HANG_FOR_TEST: its loop spins forever
    with EmulatedBoard(PARAMS, test_hooks=True) as board:
        robot = SerialBackend(board.port, PARAMS, **TOLERANT)
        robot.open()
        try:
            run(robot, Command.velocity([1.0, 1.0, 1.0]), 20)
            robot._send(P.HangForTest())
            with pytest.raises(LinkLostError, match=r"reset .*flags 0x08"):
                for _ in range(100):
                    robot.step()
            s = board.state()
            assert s["resets"] == 1
            # motors off once the watchdog (120 ms) reset the MCU: firmware time from the hang
            assert 0.1 <= s["pwm_zero_t"] - s["rx_last_t"] <= 0.15
            robot.close()
            with pytest.warns(RuntimeWarning, match="hardware watchdog"):
                robot.open()
            assert robot.hello.reset_flags & 0x08
            assert robot.read().status == 0  # cleared on open
        finally:
            robot.close()


def test_opening_the_port_resets_the_board_like_an_uno():
    with EmulatedBoard(PARAMS, reset_on_open=True) as board:
        assert board.state()["resets"] == 0
        # the hello comes after the reset
        with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
            assert board.state()["resets"] == 1
            assert robot.hello.protocol_version == P.VERSION
            assert robot.home().extra["status_bits"] & 0x07 == 0x07
        # reopening resets it again
        with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
            assert board.state()["resets"] == 2
            assert robot.read().extra["status_bits"] & 0x07 == 0  # homing is lost


def test_a_refused_setpoint_raises_with_the_reason(board):
    with SerialBackend(board.port, PARAMS, **TOLERANT) as robot:
        robot.write(Command.velocity([0.1, 0.1, 0.1]))
        robot.step()
        robot._request(P.SetMode(P.MODE_PWM))  # behind the backend's back
        with pytest.raises(BoardRefusedError, match="refused the SetVelocity command: bad mode"):
            for _ in range(10):
                robot.step()


def test_a_late_refusal_is_not_taken_for_a_later_frame_with_the_same_seq(board):
    """Sequence numbers wrap after 256 frames: the BAD_MODE ACK of a homing keep-alive that
    came after the homing ended must not be matched to the setpoint that reuses its number
    (seen as a false "the board refused the SetPwm command: bad mode" in long runs)."""
    with SerialBackend(board.port, PARAMS, mode="pwm", control_period=0.002,
                       **TOLERANT) as robot:
        robot.home()
        robot._send(P.Home(0, 0.0, 0))  # a keep-alive after the end: refused, BAD_MODE
        robot.write(Command.pwm(np.zeros(3)))
        for _ in range(300):  # past the wrap of the 8-bit sequence number
            robot.step()

"""The firmware's stop path on the emulated board (the real ELF in simavr), measured in
firmware time: only motion commands feed the link watchdog, the watchdog is bounded to
500 ms, a hung loop stops the motors within 150 ms and the next hello reports the watchdog
reset, the motor pins are the first thing the reset code drives, an RX flood is counted to
the byte, SYNC-dense garbage does not make the control tick late, and a setpoint flood still
gets whole frames through.

A raw client (pyserial + :mod:`falcon_twin.protocol`) talks to the board here instead of
:class:`SerialBackend`, so nothing feeds the watchdog behind the test's back. The board waits
for a client stalled by a loaded machine (tests/emulated.py ``PACED``): every client here keeps
reading while it waits, and every bound is in firmware time, so a stall can neither trip the
watchdog nor stretch a measured time; waits on the test's side end on the board's clock.
"""

from __future__ import annotations

import re
import subprocess
import time

import numpy as np
import pytest
import serial
from emulated import PACED

from falcon_twin import protocol as P
from falcon_twin.backends.emulator import EmulatedBoard, firmware_elf
from falcon_twin.backends.serial import SerialBackend
from falcon_twin.params import FalconParams

PARAMS = FalconParams()


class RawLink:
    """Frames to and from the board, nothing sent unless the test says so."""

    def __init__(self, port: str, baudrate: int = 1_000_000) -> None:
        self.io = serial.Serial(port, baudrate, timeout=0.01)
        self.parser = P.FrameParser()
        self.seq = 0
        self.frames: list[tuple[float, P._Message]] = []  # (wall time, message)

    def close(self) -> None:
        self.io.close()

    def send(self, *messages: P._Message) -> list[int]:
        data, seqs = b"", []
        for m in messages:
            data += P.encode(m, self.seq)
            seqs.append(self.seq)
            self.seq = (self.seq + 1) & 0xFF
        self.io.write(data)
        return seqs

    def pump(self) -> None:
        data = self.io.read(max(1, self.io.in_waiting))
        now = time.monotonic()
        for f in self.parser.feed(data):
            try:
                self.frames.append((now, P.decode(f)))
            except P.ProtocolError:
                pass

    def wait(self, kind, predicate=lambda m: True, timeout: float = 3.0):
        """The first message of ``kind`` received from now on that satisfies ``predicate``."""
        start = len(self.frames)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.pump()
            for _, m in self.frames[start:]:
                if isinstance(m, kind) and predicate(m):
                    return m
        pytest.fail(f"no {kind.__name__} from the board within {timeout} s")

    def request(self, message: P._Message) -> P.Ack:
        (seq,) = self.send(message)
        return self.wait(P.Ack, lambda a: a.seq == seq)

    def counters(self) -> P.Counters:
        self.send(P.GetCounters())
        return self.wait(P.Counters)

    def of(self, kind) -> list:
        return [m for _, m in self.frames if isinstance(m, kind)]

    def pump_for(self, board: EmulatedBoard, seconds: float, timeout: float = 20.0) -> None:
        """Reads what comes until ``seconds`` of firmware time have passed on ``board``."""
        t0 = board.state()["t"]
        deadline = time.monotonic() + timeout
        while board.state()["t"] - t0 < seconds:
            if time.monotonic() > deadline:
                pytest.fail(f"the board's clock did not advance {seconds} s in {timeout} s")
            self.pump()


@pytest.fixture
def board():
    with EmulatedBoard(PARAMS, theta0=(0.3, 0.2, 0.4), **PACED) as b:
        yield b


@pytest.fixture
def link(board):
    raw = RawLink(board.port)
    raw.send(P.HelloReq())
    raw.wait(P.Hello)
    yield raw
    raw.close()


def duties(board: EmulatedBoard) -> np.ndarray:
    return np.array([m["duty"] for m in board.state()["motors"]])


def test_ping_and_get_counters_alone_do_not_keep_the_motors_running(board, link):
    assert link.request(P.SetConfig(100, 10, 30)).result == P.ACK_OK  # telemetry every 1 ms
    assert link.request(P.SetMode(P.MODE_PWM)).result == P.ACK_OK
    # the pong dates the setpoint from below: the PING is handled just before it, so the
    # watchdog (fed by the setpoint's last byte) trips more than 100 ms after the pong
    link.send(P.Ping(1), P.SetPwm((120, 120, 120)))
    t_set = link.wait(P.Pong, lambda p: p.token == 1).time_us
    link.pump_for(board, 0.004)  # the duty reaches the pins at the next 2 ms control tick
    assert np.all(duties(board) > 0)
    # from now on only PING and GET_COUNTERS, every few ms, until the board stops
    token, deadline = 2, time.monotonic() + 20.0
    while time.monotonic() < deadline:
        link.send(P.Ping(token), P.GetCounters())
        token += 1
        time.sleep(0.003)
        link.pump()
        tripped = [t for t in link.of(P.Telemetry) if t.faults & P.FAULT_WATCHDOG]
        if tripped:
            break
    else:
        pytest.fail("the link watchdog never tripped while the PC only pinged")
    t_trip = tripped[0].time_us  # the first telemetry frame after the trip (1 ms period)
    latency = (t_trip - t_set) * 1e-6
    # checked every loop (gap below 2 ms), reported by the next 1 ms telemetry frame
    assert 0.100 < latency <= 0.100 + 0.004, latency
    # the pings did reach the board meanwhile and were answered: they just do not feed it
    answered = [p for p in link.of(P.Pong) if t_set < p.time_us < t_trip]
    assert len(answered) >= 10
    assert tripped[0].mode == P.MODE_IDLE and tripped[0].pwm == (0, 0, 0)
    link.pump()
    assert np.all(duties(board) == 0)
    assert link.counters().watchdog_trips == 1


def test_link_watchdog_above_500_ms_is_refused(board, link):
    assert link.request(P.SetConfig(501, 100, 30)).result == P.ACK_BAD_VALUE
    assert link.request(P.SetConfig(60000, 100, 30)).result == P.ACK_BAD_VALUE
    assert link.request(P.SetConfig(500, 100, 30)).result == P.ACK_OK
    link.send(P.HelloReq())
    assert link.wait(P.Hello).watchdog_ms == 500
    with pytest.raises(ValueError, match=r"watchdog must be within 0.01..0.5 s"):
        SerialBackend(board.port, PARAMS, watchdog=0.6)


def test_homing_keepalive_feeds_the_watchdog_and_ping_does_not(board, link):
    assert link.request(P.Home(0x07, -0.5 * PARAMS.counts_per_radian, 20000)).result == 0
    t0 = board.state()["t"]
    # pings only, every 5 ms of firmware time for 0.2 s: homing must stop after the 100 ms
    # watchdog (homing from 0.2-0.4 rad at 0.5 rad/s takes longer than that)
    while board.state()["t"] - t0 < 0.2:
        link.send(P.Ping(0))
        link.pump_for(board, 0.005)
    tel = link.wait(P.Telemetry)
    assert tel.faults & P.FAULT_WATCHDOG and tel.mode == P.MODE_IDLE
    assert link.request(P.ClearFaults()).result == P.ACK_OK
    # with the keep-alive (HOME, mask 0) every 20 ms of firmware time homing runs to its end
    assert link.request(P.Home(0x07, -0.5 * PARAMS.counts_per_radian, 20000)).result == 0
    since = len(link.frames)  # telemetry from before this HOME's ACK does not count
    deadline = time.monotonic() + 60
    t = None
    while time.monotonic() < deadline:
        link.send(P.Home(0, 0.0, 0))
        link.pump_for(board, 0.02)
        after = [m for _, m in link.frames[since:] if isinstance(m, P.Telemetry)]
        t = after[-1] if after else None
        if t is not None and t.mode == P.MODE_IDLE:
            break
    assert t is not None and t.mode == P.MODE_IDLE, t
    assert t.faults == 0 and t.status & 0x07 == 0x07, (t.faults, t.status)
    # once idle, a late keep-alive is refused and starts nothing
    assert link.request(P.Home(0, 0.0, 0)).result == P.ACK_BAD_MODE
    assert np.all(duties(board) == 0)


def test_reset_code_drives_the_motor_pins_low_before_anything_else():
    # the reset vector of the built ELF jumps straight to the .init0 code that drives the
    # six motor pins low (PORT bit cleared, then DDR bit set) before the C runtime
    elf = firmware_elf(1_000_000)
    dis = subprocess.run(["avr-objdump", "-d", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    m = re.search(r"^\s+0:\s+(?:\w\w )+\s+jmp\s+0x(\w+)", dis, re.M)
    assert m, "no reset vector in the disassembly"
    body = dis[dis.index(f"{int(m.group(1), 16):08x} <"):]
    ops = re.findall(r"^\s+\w+:\s+(?:\w\w )+\s+(\w+)\s+([^;\n]*)", body, re.M)[:12]
    want = ([("cbi", f"0x0b, {b}") for b in (4, 5, 6, 7)] + [("cbi", f"0x05, {b}") for b in (0, 1)]
            + [("sbi", f"0x0a, {b}") for b in (4, 5, 6, 7)]
            + [("sbi", f"0x04, {b}") for b in (0, 1)])
    assert [(op, arg.strip()) for op, arg in ops] == want


def test_hung_loop_stops_the_motors_within_150_ms_and_the_hello_reports_it():
    with EmulatedBoard(PARAMS, test_hooks=True, **PACED) as board:
        link = RawLink(board.port)
        try:
            link.send(P.HelloReq())
            assert link.wait(P.Hello).reset_flags & 0x08 == 0
            assert link.request(P.SetMode(P.MODE_PWM)).result == P.ACK_OK
            link.send(P.SetPwm((150, 150, 150)))
            link.pump_for(board, 0.01)  # firmware time: the next 2 ms control tick and more
            assert np.all(duties(board) > 0)
            link.send(P.HangForTest())
            hello = link.wait(P.Hello, timeout=5.0)  # the board's boot hello after the reset
            s = board.state()
            assert s["resets"] == 1
            # firmware time from the hang frame's last byte to all duties zero
            assert 0.100 <= s["pwm_zero_t"] - s["rx_last_t"] <= 0.150
            assert hello.reset_flags == 0x08  # WDRF: the hardware watchdog
            tel = link.wait(P.Telemetry)
            assert tel.faults & P.FAULT_WDT_RESET and tel.mode == P.MODE_IDLE
            assert np.all(duties(board) == 0)
        finally:
            link.close()


def _cascade(windows: int) -> bytes:
    """SYNC-dense garbage: candidate frames every 3 bytes, each one's LEN chosen to end inside
    the previous one's bytes, so every failed CRC re-scans a few dozen bytes."""
    out = bytearray()
    for _ in range(windows):
        win = bytearray(P.OVERHEAD + P.MAX_PAYLOAD)
        for k in range(0, len(win) - 2, 3):
            win[k], win[k + 1] = P.SYNC0, P.SYNC1
            win[k + 2] = max(0, len(win) - k - P.OVERHEAD)
        out += win
    return bytes(out)


def _drain(board: EmulatedBoard, link: RawLink, total: int, timeout: float = 20.0) -> None:
    """Until the emulated UART has received ``total`` bytes, and 50 ms of firmware time more
    (beyond the parser's 20 ms inter-byte timeout: the flood's last partial frame is dropped
    before the next request comes); the client reads meanwhile."""
    deadline = time.monotonic() + timeout
    while board.state()["rx_bytes"] < total:
        if time.monotonic() > deadline:
            pytest.fail("the emulator did not deliver the flood")
        link.pump()
    link.pump_for(board, 0.05)


def test_rx_flood_is_counted_to_the_byte(board, link):
    link.request(P.SetConfig(100, 0, 30))  # telemetry off: a quiet line back
    garbage = _cascade(400)  # 22 kB at the line rate, far more than the board can parse
    # counted from a quiet moment (bytes the emulated UART got before the firmware enabled
    # its receiver never reached the firmware, like on a real UART)
    c0 = link.counters()
    r0 = board.state()["rx_bytes"]  # bytes the emulated UART received
    link.io.write(garbage)
    _drain(board, link, r0 + len(garbage))
    c = link.counters()
    received = board.state()["rx_bytes"] - r0
    overflow = c.rx_overflow - c0.rx_overflow
    assert overflow > 1000  # the receive ring overflowed, and that was counted
    # each received byte was parsed or counted as dropped (simavr has no hardware overrun)
    assert (c.rx_bytes - c0.rx_bytes) + overflow + (c.rx_hw_errors - c0.rx_hw_errors) == received
    assert c.rx_errors - c0.rx_errors >= overflow
    assert link.request(P.SetMode(P.MODE_IDLE)).result == P.ACK_OK  # the link still works


def test_sync_dense_garbage_does_not_make_the_control_tick_late(board, link):
    link.request(P.SetConfig(100, 100, 30))  # telemetry every 10 ms
    garbage = _cascade(800)  # 44 kB: 0.48 s on the line at 1 Mbaud
    c0 = link.counters()  # also restarts the longest-loop-gap measurement
    s0 = board.state()
    t0, total = s0["t"], s0["rx_bytes"] + len(garbage)
    link.io.write(garbage)
    _drain(board, link, total)
    span = board.state()["t"] - t0
    c1 = link.counters()
    assert span > 0.34  # firmware time the garbage kept coming
    assert c1.rx_overflow - c0.rx_overflow > 0  # it was more than the board could parse...
    assert c1.loop_overruns == c0.loop_overruns  # ...yet no control tick came late
    # poll (tick, telemetry) + the parse phase (until the tick is due, at most 1 ms): no gap
    # reaches a control period (the firmware before this bound: 22 ms gaps, 45 late ticks)
    assert c1.max_loop_gap_us < P.CONTROL_PERIOD_US, c1.max_loop_gap_us


def test_a_setpoint_flood_at_the_line_rate_still_gets_frames_through(board, link):
    # back-to-back SET_VELOCITY frames for 0.3 s at 1 Mbaud (5263 frames/s, far more than the
    # board parses): the receive ring overflows (counted), yet whole frames keep getting
    # through (measured 1190-1235 per firmware second; a full ring that took single bytes
    # again cut nearly every frame: 9-20 per second), so the link watchdog never trips
    assert link.request(P.SetConfig(100, 100, 30)).result == P.ACK_OK  # telemetry every 10 ms
    assert link.request(P.SetMode(P.MODE_VELOCITY)).result == P.ACK_OK
    n = 1580
    flood = b"".join(P.encode(P.SetVelocity((0.0, 0.0, 0.0)), (link.seq + k) & 0xFF)
                     for k in range(n))
    link.seq = (link.seq + n) & 0xFF
    c0 = link.counters()
    s0 = board.state()
    link.io.write(flood)
    _drain(board, link, s0["rx_bytes"] + len(flood))
    span = board.state()["t"] - s0["t"]  # firmware time
    c1 = link.counters()
    assert c1.rx_overflow - c0.rx_overflow > 10_000  # far more than the board could parse
    accepted = c1.rx_ok - c0.rx_ok - 1  # less the GET_COUNTERS
    assert accepted / span > 600, (accepted, span)
    assert c1.watchdog_trips == c0.watchdog_trips and c1.faults == 0
    assert c1.loop_overruns == c0.loop_overruns
    assert c1.max_loop_gap_us < P.CONTROL_PERIOD_US, c1.max_loop_gap_us

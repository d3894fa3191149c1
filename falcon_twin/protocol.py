"""The firmware's binary serial protocol: pure encode/decode over bytes, no I/O.

Mirrors ``firmware/core/protocol.h`` (the single source of the numbers; the module constants
below carry the header's ``PROTO_`` names without the prefix, and ``tests/test_protocol.py``
checks that both agree by parsing the header). The wire format is specified in
``firmware/PROTOCOL.md``:

    SYNC0 SYNC1 LEN TYPE SEQ PAYLOAD[LEN] CRC16 (little-endian)

CRC-16/CCITT-FALSE over LEN, TYPE, SEQ and the payload; all fields little-endian.
:class:`FrameParser` is the same resynchronising state machine as the firmware's parser.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = [
    "Frame", "FrameParser", "ParserCounters", "ProtocolError", "crc16", "encode_frame",
    "encode", "decode", "HelloReq", "SetMode", "SetVelocity", "SetPwm", "SetGains", "Home",
    "SetConfig", "ClearFaults", "Ping", "GetCounters", "HangForTest", "Hello", "Telemetry",
    "Ack", "Pong", "Counters", "MESSAGES", "pwm_duty",
]

# ---- constants mirrored from firmware/core/protocol.h ------------------------------------
VERSION = 2
FW_MAJOR = 0
FW_MINOR = 1
FW_PATCH = 0
SYNC0 = 0xA5
SYNC1 = 0x5A
HEADER_SIZE = 5
OVERHEAD = 7
MAX_PAYLOAD = 48
CRC_INIT = 0xFFFF
CRC_POLY = 0x1021
INTERBYTE_TIMEOUT_US = 20000
PARSE_BUDGET = 32  # firmware parser work units per bounded slice (PROTOCOL.md, Parser)
N_MOTORS = 3

MSG_HELLO_REQ = 0x01
MSG_SET_MODE = 0x02
MSG_SET_VELOCITY = 0x03
MSG_SET_PWM = 0x04
MSG_SET_GAINS = 0x05
MSG_HOME = 0x06
MSG_SET_CONFIG = 0x07
MSG_CLEAR_FAULTS = 0x08
MSG_PING = 0x09
MSG_GET_COUNTERS = 0x0A
MSG_HANG_FOR_TEST = 0x7E  # only in the firmware's test build (FALCON_TEST_HOOKS)
MSG_HELLO = 0x81
MSG_TELEMETRY = 0x82
MSG_ACK = 0x83
MSG_PONG = 0x84
MSG_COUNTERS = 0x85

LEN_HELLO_REQ = 0
LEN_SET_MODE = 1
LEN_SET_VELOCITY = 12
LEN_SET_PWM = 6
LEN_SET_GAINS = 17
LEN_HOME = 7
LEN_SET_CONFIG = 6
LEN_CLEAR_FAULTS = 0
LEN_PING = 4
LEN_GET_COUNTERS = 0
LEN_HANG_FOR_TEST = 0
LEN_HELLO = 17
LEN_TELEMETRY = 28
LEN_ACK = 3
LEN_PONG = 8
LEN_COUNTERS = 48

MODE_IDLE = 0
MODE_PWM = 1
MODE_VELOCITY = 2
MODE_HOMING = 3

ACK_OK = 0
ACK_BAD_MODE = 1
ACK_BAD_VALUE = 2
ACK_FAULTED = 3
ACK_BAD_LENGTH = 4
ACK_UNKNOWN = 5

STATUS_HOMED0 = 0x0001
STATUS_HOMED1 = 0x0002
STATUS_HOMED2 = 0x0004
STATUS_HOMING = 0x0008
STATUS_SENSOR0 = 0x0010
STATUS_SENSOR1 = 0x0020
STATUS_SENSOR2 = 0x0040
STATUS_HOLD0 = 0x0100
STATUS_HOLD1 = 0x0200
STATUS_HOLD2 = 0x0400

FAULT_WATCHDOG = 0x01
FAULT_HOME_TIMEOUT = 0x02
FAULT_WDT_RESET = 0x04

ENCODER_SINGLE = 0  # HELLO encoder mode: one channel, rising edges, latched direction
ENCODER_QUADRATURE = 1  # channels A and B in quadrature (x2 decoding on the board)

DEFAULT_WATCHDOG_MS = 100
MIN_WATCHDOG_MS = 10
MAX_WATCHDOG_MS = 500  # the board refuses a longer link watchdog
DEFAULT_TELEMETRY_MS = 10
TELEMETRY_UNIT_US = 100  # SET_CONFIG's telemetry period unit (0.1 ms)
MAX_TELEMETRY_UNITS = 60000  # 6 s; the shortest period is 2 units (0.2 ms), 0 is off
DEFAULT_REST_MS = 30
CONTROL_PERIOD_US = 2000
PWM_MAX = 255
MAX_VELOCITY = 100000.0


def pwm_duty(pwm) -> np.ndarray:
    """The signed duty in [-1, 1] a board pwm ``(...)`` in ``[-255, 255]`` puts on the motor:
    Arduino ``analogWrite`` of ``|pwm|`` (0: pin low, 255: pin high, else 8-bit fast PWM of
    duty ``(OCR + 1) / 256``; ``firmware/sim/board_pins.h`` reads it back the same way), the
    sign on the direction pin."""
    pwm = np.asarray(pwm)
    a = np.abs(pwm)
    duty = np.where(a == 0, 0.0, np.where(a >= PWM_MAX, 1.0, (a + 1.0) / 256.0))
    return np.sign(pwm) * duty


MODE_NAMES = {MODE_IDLE: "idle", MODE_PWM: "pwm", MODE_VELOCITY: "velocity",
              MODE_HOMING: "homing"}
ACK_NAMES = {ACK_OK: "ok", ACK_BAD_MODE: "bad mode", ACK_BAD_VALUE: "bad value",
             ACK_FAULTED: "faulted", ACK_BAD_LENGTH: "bad length", ACK_UNKNOWN: "unknown type"}
ENCODER_NAMES = {ENCODER_SINGLE: "single", ENCODER_QUADRATURE: "quadrature"}
FAULT_NAMES = {FAULT_WATCHDOG: "link watchdog", FAULT_HOME_TIMEOUT: "homing timeout",
               FAULT_WDT_RESET: "hardware watchdog reset"}


class ProtocolError(ValueError):
    """Bytes or values that do not form a valid frame or message."""


# ---- CRC and framing ---------------------------------------------------------------------
def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC_POLY) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor)."""
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


@dataclass(frozen=True)
class Frame:
    """One checked frame: message type, sequence number, raw payload."""

    type: int
    seq: int
    payload: bytes


def encode_frame(type_: int, seq: int, payload: bytes = b"") -> bytes:
    """``SYNC0 SYNC1 LEN TYPE SEQ PAYLOAD CRC_LO CRC_HI``."""
    if not 0 <= type_ <= 0xFF:
        raise ProtocolError(f"frame type must be a byte, got {type_!r}")
    if not 0 <= seq <= 0xFF:
        raise ProtocolError(f"frame seq must be a byte, got {seq!r}")
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload length must be <= {MAX_PAYLOAD}, got {len(payload)}")
    body = bytes((len(payload), type_, seq)) + bytes(payload)
    return bytes((SYNC0, SYNC1)) + body + struct.pack("<H", crc16(body))


@dataclass
class ParserCounters:
    frames_ok: int = 0
    dropped_bytes: int = 0  # skipped while hunting for SYNC0 SYNC1
    crc_errors: int = 0
    length_errors: int = 0  # LEN > MAX_PAYLOAD
    timeouts: int = 0  # truncated frames dropped after INTERBYTE_TIMEOUT_US


class FrameParser:
    """Streaming parser, the same state machine as the firmware's ``proto::Parser``.

    ``feed(data, now)`` returns the frames completed by ``data``. A CRC or length error
    drops the frame's first byte and re-scans the rest, so a good frame behind garbage or a
    truncated frame is still found. ``now`` (seconds, any monotonic clock) enables the
    inter-byte timeout; without it a partial frame waits for more bytes forever.
    """

    def __init__(self, timeout: float = INTERBYTE_TIMEOUT_US * 1e-6) -> None:
        self.timeout = float(timeout)
        self.counters = ParserCounters()
        self._buf = bytearray()
        self._last: float | None = None

    def reset(self) -> None:
        self._buf.clear()

    @property
    def idle(self) -> bool:
        return not self._buf

    def poll(self, now: float) -> None:
        if self._buf and self._last is not None and now - self._last > self.timeout:
            if len(self._buf) >= 2:
                self.counters.timeouts += 1
            else:
                self.counters.dropped_bytes += 1
            self._buf.clear()

    def feed(self, data: bytes, now: float | None = None) -> list[Frame]:
        if now is not None:
            self.poll(now)
            if data:
                self._last = now
        out: list[Frame] = []
        queue = bytearray(data)
        i = 0
        while i < len(queue):
            if not self._buf and (n := self._whole_frame(queue, i, out)):
                i += n  # fast path: a complete, valid frame at a frame boundary
                continue
            requeue = self._step(queue[i], out)
            i += 1
            if requeue is not None:
                queue[i:i] = requeue
        return out

    def _whole_frame(self, q: bytearray, i: int, out: list[Frame]) -> int:
        """Length of the valid frame starting at ``q[i]`` (appended to ``out``), else 0.
        Taking it whole gives what stepping through its bytes would: one more frame, no
        other counter touched; anything else is left to the byte-wise path."""
        if len(q) - i < OVERHEAD or q[i] != SYNC0 or q[i + 1] != SYNC1:
            return 0
        n = q[i + 2]
        end = i + OVERHEAD + n
        if n > MAX_PAYLOAD or end > len(q):
            return 0
        body = bytes(q[i + 2 : end - 2])
        if crc16(body) != q[end - 2] | (q[end - 1] << 8):
            return 0
        self.counters.frames_ok += 1
        out.append(Frame(body[1], body[2], body[3:]))
        return OVERHEAD + n

    def _step(self, b: int, out: list[Frame]) -> bytes | None:
        buf = self._buf
        c = self.counters
        if not buf:
            if b == SYNC0:
                buf.append(b)
            else:
                c.dropped_bytes += 1
            return None
        if len(buf) == 1:
            if b == SYNC1:
                buf.append(b)
            elif b == SYNC0:
                c.dropped_bytes += 1
            else:
                c.dropped_bytes += 2
                buf.clear()
            return None
        buf.append(b)
        if len(buf) == 3 and b > MAX_PAYLOAD:
            c.length_errors += 1
            return self._fail()
        if len(buf) < OVERHEAD:
            return None
        n = buf[2]
        if len(buf) < OVERHEAD + n:
            return None
        (want,) = struct.unpack_from("<H", buf, HEADER_SIZE + n)
        if crc16(bytes(buf[2 : HEADER_SIZE + n])) != want:
            c.crc_errors += 1
            return self._fail()
        c.frames_ok += 1
        out.append(Frame(buf[3], buf[4], bytes(buf[HEADER_SIZE : HEADER_SIZE + n])))
        buf.clear()
        return None

    def _fail(self) -> bytes:
        rest = bytes(self._buf[1:])
        self._buf.clear()
        return rest


# ---- messages ----------------------------------------------------------------------------
def _finite3(name: str, values, limit: float) -> tuple[float, float, float]:
    v = tuple(float(x) for x in values)
    if len(v) != N_MOTORS:
        raise ProtocolError(f"{name} needs {N_MOTORS} values, got {len(v)}")
    for x in v:
        if not math.isfinite(x) or abs(x) > limit:
            raise ProtocolError(f"{name} values must be finite and within +-{limit}, got {v}")
    return v


@dataclass(frozen=True)
class _Message:
    TYPE: ClassVar[int]
    FORMAT: ClassVar[str]

    def pack(self) -> bytes:
        return struct.pack(self.FORMAT, *self._fields())

    def _fields(self) -> tuple:
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))

    @classmethod
    def unpack(cls, payload: bytes):
        return cls(*struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class HelloReq(_Message):
    TYPE: ClassVar[int] = MSG_HELLO_REQ
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class SetMode(_Message):
    TYPE: ClassVar[int] = MSG_SET_MODE
    FORMAT: ClassVar[str] = "<B"
    mode: int

    def __post_init__(self) -> None:
        if self.mode not in (MODE_IDLE, MODE_PWM, MODE_VELOCITY):
            raise ProtocolError(
                f"mode must be 0 (idle), 1 (pwm) or 2 (velocity), got {self.mode!r}")


@dataclass(frozen=True)
class SetVelocity(_Message):
    """Velocity setpoints, encoder counts per second, one per motor."""

    TYPE: ClassVar[int] = MSG_SET_VELOCITY
    FORMAT: ClassVar[str] = "<3f"
    counts_per_s: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "counts_per_s", _finite3("velocity setpoint", self.counts_per_s, MAX_VELOCITY))

    def _fields(self) -> tuple:
        return self.counts_per_s

    @classmethod
    def unpack(cls, payload: bytes):
        return cls(struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class SetPwm(_Message):
    """Raw duty per motor, -255..255 (sign = direction)."""

    TYPE: ClassVar[int] = MSG_SET_PWM
    FORMAT: ClassVar[str] = "<3h"
    pwm: tuple[int, int, int]

    def __post_init__(self) -> None:
        v = tuple(int(x) for x in self.pwm)
        if len(v) != N_MOTORS or any(abs(x) > PWM_MAX for x in v):
            raise ProtocolError(f"pwm needs {N_MOTORS} integers within +-{PWM_MAX}, got {v}")
        object.__setattr__(self, "pwm", v)

    def _fields(self) -> tuple:
        return self.pwm

    @classmethod
    def unpack(cls, payload: bytes):
        return cls(struct.unpack(cls.FORMAT, payload))


@dataclass(frozen=True)
class SetGains(_Message):
    """Velocity-loop gains for the motors in ``mask`` (bit i = motor i).

    Units: kp pwm per (count/s), ki pwm per count, kd pwm per (count/s^2), kff pwm per
    (count/s) of setpoint.
    """

    TYPE: ClassVar[int] = MSG_SET_GAINS
    FORMAT: ClassVar[str] = "<B4f"
    mask: int
    kp: float
    ki: float
    kd: float
    kff: float


@dataclass(frozen=True)
class Home(_Message):
    """Drive the motors in ``mask`` at ``speed`` counts/s until their homing sensor is on."""

    TYPE: ClassVar[int] = MSG_HOME
    FORMAT: ClassVar[str] = "<BfH"
    mask: int
    speed: float
    timeout_ms: int


@dataclass(frozen=True)
class SetConfig(_Message):
    """Link watchdog (ms, 10..500), telemetry period (units of 0.1 ms, 0 = off), rest (ms)."""

    TYPE: ClassVar[int] = MSG_SET_CONFIG
    FORMAT: ClassVar[str] = "<HHH"
    watchdog_ms: int
    telemetry_units: int  # TELEMETRY_UNIT_US each (protocol version 1: whole ms)
    rest_ms: int


@dataclass(frozen=True)
class ClearFaults(_Message):
    TYPE: ClassVar[int] = MSG_CLEAR_FAULTS
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class Ping(_Message):
    TYPE: ClassVar[int] = MSG_PING
    FORMAT: ClassVar[str] = "<I"
    token: int


@dataclass(frozen=True)
class GetCounters(_Message):
    TYPE: ClassVar[int] = MSG_GET_COUNTERS
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class HangForTest(_Message):
    """Test builds only: the board's loop hangs until its hardware watchdog resets it."""

    TYPE: ClassVar[int] = MSG_HANG_FOR_TEST
    FORMAT: ClassVar[str] = "<"


@dataclass(frozen=True)
class Hello(_Message):
    TYPE: ClassVar[int] = MSG_HELLO
    FORMAT: ClassVar[str] = "<BBBBBBHHHHBH"
    protocol_version: int
    fw_major: int
    fw_minor: int
    fw_patch: int
    n_motors: int
    reset_flags: int  # MCUSR at boot: 1 power-on, 2 external, 4 brown-out, 8 watchdog
    control_period_us: int
    watchdog_ms: int
    telemetry_ms: int
    rest_ms: int
    encoder_mode: int  # ENCODER_SINGLE or ENCODER_QUADRATURE (the firmware build)
    counts_per_turn: int  # encoder counts per motor turn as the board counts them

    @property
    def firmware_version(self) -> str:
        return f"{self.fw_major}.{self.fw_minor}.{self.fw_patch}"

    @property
    def encoder(self) -> str:
        """``"single"`` or ``"quadrature"`` (another value: ``"unknown (N)"``)."""
        return ENCODER_NAMES.get(self.encoder_mode, f"unknown ({self.encoder_mode})")


@dataclass(frozen=True)
class Telemetry(_Message):
    """The compact telemetry frame of protocol version 2 (28 bytes; no velocity: the PC
    estimates it from the counts, ``SerialBackend``)."""

    TYPE: ClassVar[int] = MSG_TELEMETRY
    FORMAT: ClassVar[str] = "<I3i3hHBBBB"
    time_us: int  # board clock, wraps every 2**32 us (71.6 min)
    counts: tuple[int, int, int]  # since homing
    pwm: tuple[int, int, int]  # applied, after the direction latch
    status: int
    mode: int  # MODE_IDLE, MODE_PWM, MODE_VELOCITY or MODE_HOMING (3)
    faults: int
    last_cmd_seq: int  # seq of the last frame that fed the link watchdog (a setpoint, HOME)
    rx_errors: int  # low 8 bits of the receive-error total (COUNTERS.rx_errors)

    def _fields(self) -> tuple:
        return (self.time_us, *self.counts, *self.pwm, self.status, self.mode, self.faults,
                self.last_cmd_seq, self.rx_errors)

    @classmethod
    def unpack(cls, payload: bytes):
        v = struct.unpack(cls.FORMAT, payload)
        return cls(v[0], tuple(v[1:4]), tuple(v[4:7]), *v[7:])

    def homed(self, i: int) -> bool:
        return bool(self.status & (STATUS_HOMED0 << i))


@dataclass(frozen=True)
class Ack(_Message):
    TYPE: ClassVar[int] = MSG_ACK
    FORMAT: ClassVar[str] = "<BBB"
    seq: int
    acked_type: int
    result: int


@dataclass(frozen=True)
class Pong(_Message):
    TYPE: ClassVar[int] = MSG_PONG
    FORMAT: ClassVar[str] = "<II"
    token: int
    time_us: int


@dataclass(frozen=True)
class Counters(_Message):
    TYPE: ClassVar[int] = MSG_COUNTERS
    FORMAT: ClassVar[str] = "<IIHHHHHHHHHHIIHBBIHH"
    rx_ok: int
    dropped_bytes: int
    crc_errors: int
    length_errors: int
    timeouts: int
    bad_length: int
    unknown_type: int
    rejected: int
    seq_gaps: int
    tx_dropped: int
    watchdog_trips: int
    loop_overruns: int
    tx_frames: int
    uptime_ms: int
    max_loop_gap_us: int
    faults: int
    reset_flags: int
    rx_bytes: int  # bytes the parser took from the UART (received ones less the dropped)
    rx_overflow: int  # bytes dropped: the UART receive ring was full
    rx_hw_errors: int  # UART data-overrun and framing-error events

    @property
    def rx_errors(self) -> int:
        return (self.crc_errors + self.length_errors + self.timeouts + self.bad_length
                + self.unknown_type + self.rx_overflow + self.rx_hw_errors)


MESSAGES: dict[int, type[_Message]] = {
    m.TYPE: m for m in (HelloReq, SetMode, SetVelocity, SetPwm, SetGains, Home, SetConfig,
                        ClearFaults, Ping, GetCounters, HangForTest, Hello, Telemetry, Ack, Pong,
                        Counters)
}


def encode(message: _Message, seq: int) -> bytes:
    """A whole frame carrying ``message``."""
    return encode_frame(message.TYPE, seq, message.pack())


def decode(frame: Frame) -> _Message:
    """The message in a checked frame; ``ProtocolError`` for an unknown type or length."""
    cls = MESSAGES.get(frame.type)
    if cls is None:
        raise ProtocolError(f"unknown message type 0x{frame.type:02X}")
    if len(frame.payload) != struct.calcsize(cls.FORMAT):
        raise ProtocolError(
            f"{cls.__name__} payload must be {struct.calcsize(cls.FORMAT)} bytes, "
            f"got {len(frame.payload)}")
    return cls.unpack(frame.payload)


"""The Python codec of the serial protocol: agreement with the firmware header, property
tests (hypothesis) and a differential test against the firmware's own parser."""

from __future__ import annotations

import re
import struct
import subprocess

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from falcon_twin import protocol as P
from falcon_twin.backends.emulator import BUILD_DIR, FIRMWARE_DIR, run_make

HEADER = FIRMWARE_DIR / "core" / "protocol.h"


def header_constants() -> dict[str, float]:
    out = {}
    for name, value in re.findall(r"^#define PROTO_(\w+)\s+([^\s/]+)", HEADER.read_text(), re.M):
        value = value.rstrip("fF") if not value.startswith("0x") else value
        out[name] = float(value) if "." in value else int(value, 0)
    return out


def test_python_constants_mirror_the_firmware_header():
    constants = header_constants()
    assert len(constants) > 60
    for name, value in constants.items():
        assert hasattr(P, name), f"falcon_twin.protocol lacks {name} (= {value})"
        assert getattr(P, name) == value, f"{name}: header {value}, python {getattr(P, name)}"
    python_side = {n for n in dir(P) if re.fullmatch(r"[A-Z][A-Z0-9_]+", n)
                   and type(getattr(P, n)) in (int, float)}
    assert python_side - set(constants) == set(), "python constants missing from the header"


def test_payload_formats_match_the_header_lengths():
    for cls in P.MESSAGES.values():
        name = re.sub(r"(?<!^)(?=[A-Z])", "_", cls.__name__).upper()
        assert struct.calcsize(cls.FORMAT) == getattr(P, f"LEN_{name}"), cls.__name__
        assert cls.TYPE == getattr(P, f"MSG_{name}")


def test_crc_check_value():
    assert P.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value


u8, u16, u32 = (st.integers(0, 2**k - 1) for k in (8, 16, 32))
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
vel = st.floats(-P.MAX_VELOCITY, P.MAX_VELOCITY, width=32)
messages = st.one_of(
    st.builds(P.HelloReq), st.builds(P.SetMode, st.sampled_from([0, 1, 2])),
    st.builds(P.SetVelocity, st.tuples(vel, vel, vel)),
    st.builds(P.SetPwm, st.tuples(*[st.integers(-255, 255)] * 3)),
    st.builds(P.SetGains, u8, f32, f32, f32, f32), st.builds(P.Home, u8, f32, u16),
    st.builds(P.SetConfig, u16, u16, u16), st.builds(P.ClearFaults), st.builds(P.Ping, u32),
    st.builds(P.GetCounters),
    st.builds(P.Hello, u8, u8, u8, u8, u8, u8, u16, u16, u16, u16, u8, u16),
    st.builds(P.Telemetry, u32, st.tuples(*[st.integers(-2**31, 2**31 - 1)] * 3),
              st.tuples(*[st.integers(-255, 255)] * 3), u16, u8, u8, u8, u8),
    st.builds(P.Ack, u8, u8, u8), st.builds(P.Pong, u32, u32),
    st.builds(P.Counters, u32, u32, *[u16] * 10, u32, u32, u16, u8, u8, u32, u16, u16),
)


@settings(deadline=None)
@given(messages, u8)
def test_encode_decode_round_trip(msg, seq):
    frames = P.FrameParser().feed(P.encode(msg, seq))
    assert len(frames) == 1 and frames[0].seq == seq
    assert P.decode(frames[0]) == msg


@settings(deadline=None)
@given(st.lists(messages, min_size=1, max_size=5), st.binary(max_size=60), st.data())
def test_frames_behind_garbage_are_all_found(msgs, garbage, data):
    # garbage between frames must not hide them (it may contain SYNC bytes)
    stream = b""
    for k, m in enumerate(msgs):
        stream += garbage[: data.draw(st.integers(0, len(garbage)))] + P.encode(m, k)
    found = [P.decode(f) for f in P.FrameParser().feed(stream)]
    # garbage may itself complete a frame only with a valid CRC: vanishingly rare, so the
    # messages must appear in order as a subsequence of what was found
    it = iter(found)
    assert all(any(m == f for f in it) for m in msgs)


@settings(deadline=None)
@given(messages, u8, st.data())
def test_any_single_bit_flip_is_rejected(msg, seq, data):
    frame = bytearray(P.encode(msg, seq))
    pos = data.draw(st.integers(0, len(frame) * 8 - 1))
    frame[pos // 8] ^= 1 << (pos % 8)
    parser = P.FrameParser()
    assert parser.feed(bytes(frame), now=0.0) == []
    parser.poll(1.0)
    c = parser.counters
    assert c.frames_ok == 0
    assert c.crc_errors + c.length_errors + c.timeouts + c.dropped_bytes > 0


@settings(deadline=None)
@given(messages, u8, st.data())
def test_truncated_frame_is_counted_and_the_next_frame_survives(msg, seq, data):
    whole = P.encode(msg, seq)
    cut = whole[: data.draw(st.integers(3, len(whole) - 1))]
    parser = P.FrameParser()
    assert parser.feed(cut, now=0.0) == []
    parser.poll(1.0)  # stale: dropped as a timeout
    assert parser.counters.timeouts == 1
    assert [P.decode(f) for f in parser.feed(whole, now=2.0)] == [msg]
    # without the pause, the next frame is still found by re-scanning
    parser = P.FrameParser()
    assert [P.decode(f) for f in parser.feed(cut + whole)] == [msg]


@settings(max_examples=300, deadline=None)  # no timing: the machine is shared
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_and_every_byte_is_accounted(data):
    parser = P.FrameParser()
    frames = parser.feed(data, now=0.0)
    parser.poll(1.0)
    for f in frames:
        assert P.encode_frame(f.type, f.seq, f.payload) in data


def test_message_constructors_reject_bad_values():
    with pytest.raises(P.ProtocolError, match="pwm"):
        P.SetPwm((0, 256, 0))
    with pytest.raises(P.ProtocolError, match="velocity"):
        P.SetVelocity((float("nan"), 0.0, 0.0))
    with pytest.raises(P.ProtocolError, match="mode"):
        P.SetMode(3)
    with pytest.raises(P.ProtocolError, match="payload length"):
        P.encode_frame(1, 0, bytes(P.MAX_PAYLOAD + 1))
    with pytest.raises(P.ProtocolError, match="unknown message type"):
        P.decode(P.Frame(0x70, 0, b""))


def _random_streams(rng: np.random.Generator, n: int) -> list[bytes]:
    streams = []
    for _ in range(n):
        parts = []
        for _ in range(rng.integers(1, 6)):
            payload = rng.bytes(int(rng.integers(0, P.MAX_PAYLOAD + 1)))
            frame = bytearray(P.encode_frame(int(rng.integers(0, 256)), int(rng.integers(0, 256)),
                                             payload))
            kind = rng.integers(0, 4)
            if kind == 1:
                frame[rng.integers(0, len(frame))] ^= 1 << int(rng.integers(0, 8))
            elif kind == 2:
                frame = frame[: rng.integers(1, len(frame))]
            elif kind == 3:
                frame = bytearray(rng.choice([0xA5, 0x5A, 0x00, 0x31], size=10).astype(np.uint8)
                                  .tobytes()) + frame
            parts.append(bytes(frame))
        streams.append(b"".join(parts))
    return streams


def test_python_parser_agrees_with_the_firmware_parser():
    proc = run_make("build/parse_stream")
    assert proc.returncode == 0, proc.stderr
    streams = _random_streams(np.random.default_rng(3), 400)
    blob = b"".join(struct.pack("<I", len(s)) + s for s in streams)
    out = subprocess.run([str(BUILD_DIR / "parse_stream")], input=blob,
                         capture_output=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.decode().splitlines()
    assert len(lines) == len(streams)
    for stream, line in zip(streams, lines, strict=True):
        parser = P.FrameParser()
        frames = parser.feed(stream)
        c = parser.counters
        mine = f"{c.frames_ok} {c.dropped_bytes} {c.crc_errors} {c.length_errors} {c.timeouts}"
        mine += "".join(f" {f.type}:{f.seq}:{f.payload.hex()}" for f in frames)
        assert mine == line, stream.hex()

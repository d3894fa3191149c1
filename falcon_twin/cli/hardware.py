"""CLI of the hardware backend: ``falcon-twin hardware check --port PORT``.

Prints the board's firmware and protocol versions, its error and traffic counters, and runs a
short motor test (each joint at +-``--speed`` deg/s for ``--duration`` s in the board's
velocity mode), reporting the measured speed. ``--emulator`` checks the emulated board
instead (the real firmware in simavr, ``firmware/README.md``).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from falcon_twin.backends.base import Command
from falcon_twin.backends.serial import SerialBackend
from falcon_twin.cli.common import positive_float, positive_int
from falcon_twin.params import FalconParams

__all__ = ["register", "check"]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hardware", help="the Arduino board: check the link, firmware and motors")
    hsub = p.add_subparsers(dest="hardware_command", metavar="ACTION", required=True)
    q = hsub.add_parser("check", help="print firmware version, counters and a short motor test")
    where = q.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial port of the board, e.g. /dev/ttyACM0")
    where.add_argument("--emulator", action="store_true",
                       help="check the emulated board (firmware in simavr) instead")
    q.add_argument("--baud", type=positive_int, default=1_000_000,
                   help="baud rate of the firmware build (default 1000000)")
    q.add_argument("--speed", type=positive_float, default=60.0,
                   help="joint speed of the motor test, deg/s (default 60)")
    q.add_argument("--duration", type=positive_float, default=0.3,
                   help="seconds per direction of the motor test (default 0.3)")
    q.add_argument("--no-motors", action="store_true", help="skip the motor test")
    q.set_defaults(func=_check)


def _check(args: argparse.Namespace) -> int:
    if not 0 < args.speed <= 360:
        raise ValueError(f"--speed must be within 0..360 deg/s, got {args.speed!r}")
    if not 0 < args.duration <= 5:
        raise ValueError(f"--duration must be within 0..5 s, got {args.duration!r}")
    params = FalconParams()
    if args.emulator:
        from falcon_twin.backends.emulator import HOST_LEAD, EmulatedBoard

        # the board waits for this process if a loaded machine stalls it (host_lead): the
        # check is of the firmware and the link, not of this PC's scheduling
        with EmulatedBoard(params, baudrate=args.baud, host_lead=HOST_LEAD) as board:
            print(f"emulated board on {board.port} ({args.baud} baud)")
            return check(board.port, params, args.baud, math.radians(args.speed),
                         args.duration, not args.no_motors)
    return check(args.port, params, args.baud, math.radians(args.speed), args.duration,
                 not args.no_motors)


def check(port: str, params: FalconParams, baudrate: int, speed: float, duration: float,
          motors: bool = True, out=None) -> int:
    """The ``hardware check`` report to ``out`` (default: the current ``sys.stdout``);
    ``speed`` rad/s, ``duration`` s. Returns the exit code (0 all fine, 1 a motor did not
    follow)."""
    out = sys.stdout if out is None else out
    with SerialBackend(port, params, baudrate=baudrate) as robot:
        h = robot.hello
        print(f"firmware {h.firmware_version}, protocol {h.protocol_version}, {h.n_motors} "
              f"motors, control period {h.control_period_us} us, reset flags 0x{h.reset_flags:02X}",
              file=out)
        c = robot.counters()
        print(f"uptime {c.uptime_ms / 1000:.1f} s; frames received {c.rx_ok}, sent {c.tx_frames}; "
              f"errors: crc {c.crc_errors}, length {c.length_errors}, truncated {c.timeouts}, "
              f"bad length {c.bad_length}, unknown {c.unknown_type}, refused {c.rejected}, "
              f"dropped bytes {c.dropped_bytes}, seq gaps {c.seq_gaps}; tx dropped {c.tx_dropped}; "
              f"watchdog trips {c.watchdog_trips}; longest loop gap {c.max_loop_gap_us} us",
              file=out)
        rtt = [robot.ping(k)[0] for k in range(20)]
        print(f"round trip (PING): median {np.median(rtt) * 1e3:.2f} ms, "
              f"max {np.max(rtt) * 1e3:.2f} ms", file=out)
        if not motors:
            return 0
        ok = True
        steps = max(1, round(duration / robot.control_period))
        for sign in (1.0, -1.0):
            robot.write(Command.velocity(np.full(3, sign * speed)))
            states = [robot.step() for _ in range(steps)]
            late = states[len(states) // 2:]  # after the loop settled
            measured = np.mean([s.theta1_dot for s in late], axis=0)
            moved = states[-1].counts - states[0].counts
            for i in range(3):
                good = np.sign(moved[i]) == sign and abs(measured[i] - sign * speed) < 0.2 * speed
                ok &= bool(good)
                print(f"motor {i + 1}: setpoint {math.degrees(sign * speed):+.0f} deg/s, "
                      f"measured {math.degrees(measured[i]):+.1f} deg/s, moved {moved[i]:+d} "
                      f"counts  {'ok' if good else 'FAIL'}", file=out)
        robot.write(Command.velocity(np.zeros(3)))
        for _ in range(5):
            robot.step()
        return 0 if ok else 1

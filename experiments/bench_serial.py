"""Benchmark of the serial link to the emulated board: command and telemetry rates and the
round-trip latency, at 115200 and 1,000,000 baud.

The board is the real firmware ELF in simavr, throttled to real time, its UART bridged to a
pseudo-terminal (``firmware/README.md``); the PC side is :class:`SerialBackend` over pyserial.
A real Uno adds the USB-serial chip's latency (about 4 ms a round trip, NOTES), which the
pseudo-terminal does not have.

    .venv/bin/python experiments/bench_serial.py [--pings 500] [--seconds 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from falcon_twin import protocol as P
from falcon_twin.backends.base import Command
from falcon_twin.backends.emulator import EmulatedBoard
from falcon_twin.backends.serial import LinkLostError, SerialBackend
from falcon_twin.params import FalconParams


def telemetry_rate(board: EmulatedBoard, baud: int, seconds: float) -> tuple[float, int]:
    """Telemetry frames/s received with the board asked for one every millisecond."""
    with SerialBackend(board.port, baudrate=baud, control_period=0.001) as robot:
        robot.read()
        n0, t0, e0 = robot._telemetry_count, time.monotonic(), board.state()["t"]
        while time.monotonic() - t0 < seconds:
            robot._pump(True)
        n1, e1 = robot._telemetry_count, board.state()["t"]
        dropped = robot.counters().tx_dropped
    return (n1 - n0) / (e1 - e0), dropped


def command_rate(board: EmulatedBoard, baud: int, rate: float | None,
                 seconds: float) -> tuple[float, int]:
    """Velocity setpoint frames/s the board accepts, and its receive errors, with frames sent
    at ``rate`` per second (None: back to back, at the line rate)."""
    frame = P.encode(P.SetVelocity((0.0, 0.0, 0.0)), 0)
    line_rate = baud / 10 / len(frame)  # 10 bits a byte on the wire
    rate = line_rate if rate is None else min(rate, line_rate)
    with SerialBackend(board.port, baudrate=baud, control_period=0.01, watchdog=0.5,
                       link_timeout=1.0) as robot:
        robot.write(Command.velocity([0.0, 0.0, 0.0]))
        c0, e0 = robot.counters(), board.state()["t"]
        t0, sent = time.monotonic(), 0
        while (now := time.monotonic() - t0) < seconds:
            due = int(now * rate) + 1
            if due > sent:
                robot.send_raw(frame * (due - sent))
                sent = due
            robot._pump(False)
            time.sleep(0.0005)
        for k in range(20):  # every command is in once a ping comes back; an overrun
            try:              # board may lose a ping, so try again
                robot.ping(1000 + k)
                break
            except LinkLostError:
                continue
        c1, e1 = robot.counters(), board.state()["t"]
    accepted = c1.rx_ok - c0.rx_ok - 2  # less the GET_COUNTERS and PING frames
    return accepted / (e1 - e0), c1.rx_errors - c0.rx_errors + c1.dropped_bytes - c0.dropped_bytes


def round_trips(board: EmulatedBoard, baud: int, pings: int) -> np.ndarray:
    """PING -> PONG round trips (s) with telemetry running every 10 ms."""
    with SerialBackend(board.port, baudrate=baud, control_period=0.01) as robot:
        return np.array([robot.ping(k)[0] for k in range(pings)])


def loop_rate(board: EmulatedBoard, baud: int, seconds: float, period: float) -> float:
    """write + step cycles per second of a PC control loop at ``period``."""
    with SerialBackend(board.port, baudrate=baud, control_period=period) as robot:
        robot.write(Command.velocity([0.0, 0.0, 0.0]))
        robot.step()
        k, t0 = 0, time.monotonic()
        while time.monotonic() - t0 < seconds:
            robot.write(Command.velocity([0.0, 0.0, 0.0]))
            robot.step()
            k += 1
        return k / (time.monotonic() - t0)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pings", type=int, default=500)
    parser.add_argument("--seconds", type=float, default=2.0)
    args = parser.parse_args(argv)
    results = {}
    for baud in (115200, 1_000_000):
        with EmulatedBoard(FalconParams(), baudrate=baud) as board:
            wall0, emu0 = time.monotonic(), board.state()["t"]
            tel, dropped = telemetry_rate(board, baud, args.seconds)
            commands = {r: command_rate(board, baud, r, args.seconds)
                        for r in (500, 1000, 2000, None)}
            loop = loop_rate(board, baud, args.seconds, 0.005)
            rtt = round_trips(board, baud, args.pings) * 1e3
            rtf = (board.state()["t"] - emu0) / (time.monotonic() - wall0)
        p50, p90, p99 = np.percentile(rtt, [50, 90, 99])
        results[baud] = dict(telemetry_per_s=tel, telemetry_dropped=dropped,
                             commands={str(k): v for k, v in commands.items()},
                             loop_per_s=loop, real_time_factor=rtf,
                             rtt_ms=dict(p50=p50, p90=p90, p99=p99, max=float(rtt.max())))
        print(f"{baud} baud (emulator at {rtf:.2f} x real time; 1.00 unless the machine is "
              f"too loaded to keep up)")
        print(f"  telemetry asked every 1 ms: {tel:.0f} frames/s received "
              f"({dropped} not sent: TX buffer full)")
        for r, (acc, err) in commands.items():
            label = "back to back" if r is None else f"{r}/s"
            print(f"  velocity commands sent {label:>12}: {acc:6.0f}/s accepted, "
                  f"{err} bytes or frames in error")
        print(f"  PC loop (write + step) at a 5 ms period: {loop:.0f} cycles/s")
        print(f"  round trip PING->PONG over {args.pings}: p50 {p50:.2f} ms, p90 {p90:.2f} ms, "
              f"p99 {p99:.2f} ms, max {rtt.max():.2f} ms")
    print("rates per emulated (firmware) second, except the PC loop and the round trips "
          "(wall clock)")
    return results


if __name__ == "__main__":
    main()

"""Benchmark of the serial link to the emulated board: command and telemetry rates and the
round-trip latency, at 115200 and 1,000,000 baud.

The board is the real firmware ELF in simavr, throttled to real time, its UART bridged to a
pseudo-terminal (``firmware/README.md``); the PC side is :class:`SerialBackend` over pyserial.
A real Uno adds the USB-serial chip's latency, which the pseudo-terminal does not have (not
measured here).

    .venv/bin/python benchmarks/bench_serial.py [--pings 500] [--seconds 2]

The closed-loop figures (cycles per firmware second, round trip p50/p99) are the link-rate
goals of the firmware README: >= 250/s at 115200 and >= 1000/s at 1 Mbaud.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from benchrun import BenchRun, add_json_argument, goal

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


# Telemetry periods of the closed loop: the compact frame (35 bytes; simavr times 11 bits a
# byte, 3.3 ms at 115200, 0.39 ms at 1 Mbaud) fits the period with room for the PC's answer.
CLOSED_LOOP_PERIOD = {115200: 0.0035, 1_000_000: 0.0005}
GOAL_HZ = {115200: 250.0, 1_000_000: 1000.0}


class _LoggedBackend(SerialBackend):
    """SerialBackend that keeps (board time us, seq of the last setpoint) of every telemetry
    frame, for the closed loop's round trips."""

    def _reset_link_state(self) -> None:
        super()._reset_link_state()
        self.telemetry_log: list[tuple[int, int]] = []

    def _dispatch(self, frame: P.Frame, now: float) -> None:
        super()._dispatch(frame, now)
        if frame.type == P.MSG_TELEMETRY and self._telemetry is not None:
            self.telemetry_log.append((self._time_base + self._last_time_us,
                                       self._telemetry.last_cmd_seq))


def closed_loop(board: EmulatedBoard, baud: int, seconds: float) -> dict:
    """The PC in the loop, one command outstanding: each new telemetry frame goes through a
    controller (a joint P loop holding the start pose) into one velocity setpoint, and the
    next cycle waits for the next frame. Rates per firmware second and per wall second; the
    round trip of each cycle in firmware time: from the board time of the telemetry sample
    the controller used to the board time of the first telemetry frame that reports its
    setpoint accepted (the frame's last-setpoint seq)."""
    period = CLOSED_LOOP_PERIOD[baud]
    with _LoggedBackend(board.port, baudrate=baud, control_period=period) as robot:
        robot.write(Command.velocity([0.0, 0.0, 0.0]))
        robot.step()
        target = robot.read().theta1.copy()
        cycles: list[tuple[int, int]] = []  # (board us of the sample used, setpoint seq)
        wall0 = time.monotonic()
        while time.monotonic() - wall0 < seconds:
            count = robot._telemetry_count
            robot._wait_for("telemetry", lambda c=count: robot._telemetry_count > c,
                            robot.link_timeout)
            s = robot._state()
            robot.write(Command.velocity(np.clip(4.0 * (target - s.theta1), -1.0, 1.0)))
            cycles.append((robot._time_base + s.extra["time_us"], robot._stream_seqs[-1]))
        wall = time.monotonic() - wall0
        robot.step()
        log = robot.telemetry_log
        dropped = robot.counters().tx_dropped
    times = np.array([t for t, _ in log])
    seqs = np.array([q for _, q in log])
    rtt = []
    for t_k, seq in cycles:
        later = np.nonzero((times > t_k) & (((seqs - seq) & 0xFF) < 128))[0]
        if later.size:
            rtt.append((times[later[0]] - t_k) * 1e-3)  # ms
    span = (cycles[-1][0] - cycles[0][0]) * 1e-6
    return dict(period_ms=period * 1e3, cycles=len(cycles),
                rate_fw=(len(cycles) - 1) / span, rate_wall=len(cycles) / wall,
                rtt_ms=np.array(rtt), telemetry_dropped=dropped)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pings", type=int, default=500)
    parser.add_argument("--seconds", type=float, default=2.0)
    add_json_argument(parser, "serial")
    args = parser.parse_args(argv)
    bench = BenchRun(__file__, argv)
    results = {}
    for baud in (115200, 1_000_000):
        with EmulatedBoard(FalconParams(), baudrate=baud) as board:
            wall0, emu0 = time.monotonic(), board.state()["t"]
            tel, dropped = telemetry_rate(board, baud, args.seconds)
            commands = {r: command_rate(board, baud, r, args.seconds)
                        for r in (500, 1000, 2000, None)}
            loop = closed_loop(board, baud, args.seconds)
            rtt = round_trips(board, baud, args.pings) * 1e3
            rtf = (board.state()["t"] - emu0) / (time.monotonic() - wall0)
        p50, p90, p99 = np.percentile(rtt, [50, 90, 99])
        results[baud] = dict(telemetry_per_s=tel, telemetry_dropped=dropped,
                             commands={str(k): v for k, v in commands.items()},
                             loop_per_s=loop["rate_fw"], loop_per_wall_s=loop["rate_wall"],
                             loop_rtt_ms=dict(zip(("p50", "p99"), np.percentile(
                                 loop["rtt_ms"], [50, 99]), strict=True)),
                             real_time_factor=rtf,
                             rtt_ms=dict(p50=p50, p90=p90, p99=p99, max=float(rtt.max())))
        print(f"{baud} baud (emulator at {rtf:.2f} x real time; 1.00 unless the machine is "
              f"too loaded to keep up)")
        print(f"  telemetry asked every 1 ms: {tel:.0f} frames/s received "
              f"({dropped} not sent: TX buffer full)")
        for r, (acc, err) in commands.items():
            label = "back to back" if r is None else f"{r}/s"
            print(f"  velocity commands sent {label:>12}: {acc:6.0f}/s accepted, "
                  f"{err} bytes or frames in error")
        lp50, lp99 = np.percentile(loop["rtt_ms"], [50, 99])
        met = loop["rate_fw"] >= GOAL_HZ[baud]
        print(f"  closed loop (telemetry -> controller -> setpoint, one outstanding, telemetry "
              f"every {loop['period_ms']:.1f} ms): {loop['rate_fw']:.0f} cycles per firmware s "
              f"({loop['rate_wall']:.0f} per wall s), round trip sample -> setpoint reported "
              f"p50 {lp50:.2f} ms, p99 {lp99:.2f} ms (firmware time); goal "
              f">= {GOAL_HZ[baud]:.0f}/s {'met' if met else 'NOT MET'}")
        results[baud]["goal_met"] = met
        print(f"  round trip PING->PONG over {args.pings}: p50 {p50:.2f} ms, p90 {p90:.2f} ms, "
              f"p99 {p99:.2f} ms, max {rtt.max():.2f} ms")
    print("rates per emulated (firmware) second unless said; PING round trips on the wall clock")
    bench.write(args.json, {"pings": args.pings, "seconds": args.seconds,
                            "bauds": {str(b): r for b, r in results.items()}},
                [goal(f"closed loop at {b} baud, cycles per firmware second", r["loop_per_s"],
                      ">=", GOAL_HZ[b], "/s", met=r["goal_met"]) for b, r in results.items()])
    failed = [b for b, r in results.items() if not r["goal_met"]]
    if failed:
        print("FAILED: closed-loop rate below the goal: " + "; ".join(
            f"{results[b]['loop_per_s']:.0f} cycles per firmware s at {b} baud, goal "
            f">= {GOAL_HZ[b]:.0f}/s" for b in failed))
    return results


if __name__ == "__main__":
    raise SystemExit(0 if all(r["goal_met"] for r in main().values()) else 1)

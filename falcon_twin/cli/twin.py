"""CLI of the digital-twin area: ``replay``, ``compare``, ``sysid``, ``hil``.

Thin front ends over :mod:`falcon_twin.replay` and :mod:`falcon_twin.twin`; heavy imports
load only when a command runs.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

import numpy as np

from falcon_twin.cli.common import (
    add_out_argument,
    add_quiet_argument,
    add_robot_argument,
    ms,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay", help="replay one run log (and a second as a ghost) in meshcat",
        description="Animates LOG in meshcat (geometry from the compiled MuJoCo model) with "
                    "play and scrub; LOG2 is drawn as a translucent ghost. Without --html a "
                    "local server is started on --host (default 127.0.0.1, this machine only) and "
                    "the page's URL printed (Ctrl-C or SIGTERM stops it); with --html a "
                    "self-contained page is written. The page shows the log time, the run "
                    "names, play/pause, speed, front/side/top views, the path coloured by "
                    "tracking error and, for guidance runs, the targets, forbidden regions "
                    "and perforations; page.html#t=1.5 opens it paused at 1.5 s.")
    p.add_argument("log", type=Path, help="run log (CSV, falcon_twin.logs)")
    p.add_argument("log2", type=Path, nargs="?", default=None, help="second log (ghost)")
    p.add_argument("--html", type=Path, default=None, metavar="FILE",
                   help="write a self-contained page instead of serving")
    p.add_argument("--fps", type=positive_float, default=30.0,
                   help="frames per second of log time")
    p.add_argument("--probe", action="store_true", default=None,
                   help="draw the TRUS probe (default: the log's metadata)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address the server listens on (default 127.0.0.1: this machine "
                        "only; 0.0.0.0 shows the run log to the whole network)")
    p.add_argument("--http-port", type=positive_int, default=None, metavar="N",
                   help="web server's TCP port (default: the first free one from 7000); "
                        "--port is the serial device elsewhere")
    p.set_defaults(func=_replay)

    p = sub.add_parser(
        "compare", help="simulation against reality: delay, RMSE, plots and an HTML report",
        description="Reports the pipeline delay of REAL_LOG relative to SIM_LOG (measurement "
                    "sampled to its command acting on the plant, from command to response "
                    "through the robot's model; two closed-loop PWM runs of one reference), "
                    "aligns REAL_LOG on SIM_LOG by the positions' lag (cross-correlation over "
                    "the overlap of motion, with its confidence and a velocity check; warns "
                    "when the alignment makes the error larger) "
                    "and reports per-joint and Cartesian RMSE and maximum error, overlay and "
                    "error plots (PNG) and a one-page HTML report.")
    p.add_argument("sim_log", type=Path, help="simulated run log")
    p.add_argument("real_log", type=Path, help="real (or co-simulated) run log")
    add_out_argument(p, "results/compare", "report folder")
    p.add_argument("--max-delay-ms", type=positive_float, default=200.0, metavar="MS",
                   help="largest delay searched, ms (default 200)")
    p.add_argument("--clock", choices=("auto", "absolute", "start"), default="auto",
                   help="absolute: the logs' time stamps as they are; start: each log from its "
                        "first row (two runs of one reference); auto (default): start when "
                        "both logs carry a reference")
    p.set_defaults(func=_compare)

    p = sub.add_parser(
        "hil", help="co-simulation: the real firmware (simavr) driving the MuJoCo plant",
        description="Runs the firmware ELF on an emulated ATmega328P in lockstep with the "
                    "MuJoCo model (1 ms slices: PWM and direction pins into the motors, joint "
                    "angles out as encoder edges and homing-sensor levels) behind a "
                    "pseudo-terminal, paced to real time. Prints 'PTY /dev/pts/N'; connect "
                    "with --backend serial --port /dev/pts/N, or use --backend hil in "
                    "Python (falcon_twin.backends.hil.HilBackend).")
    add_robot_argument(p, role="robot of the plant (and the firmware's build)")
    p.add_argument("--link-delay-ms", type=nonnegative_float, default=0.0, metavar="MS",
                   help="delay from host to MCU, ms (default 0)")
    p.add_argument("--baud", type=int, default=1_000_000, choices=(115200, 1_000_000))
    p.add_argument("--speed", type=nonnegative_float, default=1.0,
                   help="1 = real time, 0 = free-running")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="emulated s (default: forever)")
    p.set_defaults(func=_hil)

    p = sub.add_parser(
        "excite", help="record a sysid excitation run (open-loop PWM episodes)",
        description="Homes the robot and runs open-loop PWM episodes from rest on the lower "
                    "stops (falcon_twin.twin.excite), writing the run log for falcon-twin "
                    "sysid (--out DIR/excitation.csv). --backend hil co-simulates the "
                    "firmware with a plant that may differ from --robot (--plant, "
                    "--link-delay-ms).")
    add_out_argument(p, "results/excite", "folder of the run log excitation.csv")
    p.add_argument("--backend", choices=("hil", "serial"), default="hil")
    p.add_argument("--port", default=None, help="serial port for --backend serial")
    add_robot_argument(p, role="the nominal robot")
    add_robot_argument(p, None, flag="--plant", shown="the nominal robot",
                       role="co-simulated plant, --backend hil")
    p.add_argument("--link-delay-ms", type=nonnegative_float, default=0.0, metavar="MS",
                   help="delay from host to MCU, ms, --backend hil (default 0)")
    p.add_argument("--episodes", type=positive_int, default=16,
                   help="excitation episodes (default 16)")
    p.add_argument("--seed", type=nonnegative_int, default=1)
    p.add_argument("--control-period-ms", type=positive_float, default=5.0, metavar="MS",
                   help="control period, ms (default 5)")
    add_quiet_argument(p)
    p.set_defaults(func=_excite)

    p = sub.add_parser(
        "sysid", help="identify rotor inertia, damping, dry friction and link delay",
        description="Fits I_m, c_d, coulomb_friction (motor side, shared by the motors) and "
                    "the command delay to an excitation run log (falcon_twin.twin.excite) with "
                    "mujoco.sysid, writes identified.toml (FalconParams), sysid.json, "
                    "report.md, the open-loop replays before and after (sim_before.csv, "
                    "sim_after.csv) and their compare reports.")
    p.add_argument("real_log", type=Path,
                   help="excitation run log (falcon-twin excite: PWM episodes)")
    add_out_argument(p, "results/sysid", "output folder (the optimiser's log: optimizer.log)")
    add_robot_argument(p, None, shown="the log's parameters", role="nominal robot")
    p.add_argument("--max-iters", type=positive_int, default=20, help="optimizer iterations")
    p.add_argument("--initial", choices=("stops", "measured"), default="stops",
                   help="initial pose of every episode (default: on the lower stops)")
    add_quiet_argument(p)
    p.set_defaults(func=_sysid)


def _replay(args) -> int:
    from falcon_twin.logs import RunLog
    from falcon_twin.replay import replay

    logs = [RunLog.load(args.log)] + ([RunLog.load(args.log2)] if args.log2 else [])
    if args.html is not None:
        path = replay.write_html(logs, args.html, fps=args.fps, probe=args.probe)
        print(f"wrote {path}")
        return 0
    def interrupt(signum, _frame):  # SIGTERM (timeout, kill, systemd) stops as Ctrl-C does
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        vis = replay.build(logs, fps=args.fps, probe=args.probe, host=args.host,
                           port=args.http_port)
        try:
            print(f"replay at {replay.page_url(vis)}  (meshcat's own page: {vis.url()}; "
                  "Ctrl-C to stop)")
            if args.host not in ("127.0.0.1", "localhost", "::1"):
                print(f"warning: listening on {args.host}: other machines that reach it can "
                      "open this run log", file=sys.stderr)
            sys.stdout.flush()
            while True:
                time.sleep(1.0)
        finally:
            replay.shutdown(vis)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


def _compare(args) -> int:
    from falcon_twin.logs import RunLog
    from falcon_twin.twin.compare import compare, write_report

    sim, real = RunLog.load(args.sim_log), RunLog.load(args.real_log)
    result = compare(sim, real, max_delay=ms(args.max_delay_ms), clock=args.clock)
    report = write_report(result, args.out, sim_meta=sim.meta, real_meta=real.meta)
    rmse = ", ".join(f"{v:.3f}" for v in np.degrees(result.rmse_joint))
    est = result.delay_estimate
    if result.pipeline_delay is not None:
        pl = result.pipeline
        print(f"pipeline delay {result.pipeline_delay * 1e3:.2f} ms, real relative to sim "
              f"(confidence {result.pipeline_confidence:.0%}; {result.pipeline_method}: sim "
              f"{pl['sim']['delay_s'] * 1e3:.2f} ms, real {pl['real']['delay_s'] * 1e3:.2f} ms)")
    print(f"positions' lag {result.delay * 1e3:.2f} ms (alignment; confidence "
          f"{result.confidence:.0%}, velocity "
          f"check {est['velocity_delay_s'] * 1e3:.2f} ms, clock {result.clock}); joint RMSE "
          f"[{rmse}] deg; platform RMSE {result.rmse_xyz * 1e3:.3f} mm (unaligned "
          f"{result.rmse_xyz_unaligned * 1e3:.3f} mm), max {result.max_xyz * 1e3:.3f} mm")
    for w in result.warnings:
        print(f"warning: {w}")
    print(f"report: {report}")
    return 0


def _hil(args) -> int:
    from falcon_twin.backends.hil import CoSimulation, serve_pty

    cosim = CoSimulation(args.robot, baudrate=args.baud, link_delay=ms(args.link_delay_ms))

    def ready(path: str) -> None:
        print(f"PTY {path}", flush=True)

    try:
        serve_pty(cosim, speed=args.speed, duration=args.duration, on_ready=ready)
    except KeyboardInterrupt:
        pass
    return 0


def _sysid(args) -> int:
    from falcon_twin.experiments.sysid import run_sysid

    run = run_sysid(args.real_log, args.out, params=args.robot, max_iters=args.max_iters,
                    initial=args.initial, progress=not args.quiet)
    result, summary = run["result"], run["comparison"]
    f = result.factors
    print(f"I_m x{f['armature']:.3f}, c_d x{f['damping']:.3f}, coulomb_friction "
          f"x{f['frictionloss']:.3f}, delay {result.delay * 1e3:.2f} ms")
    print(f"open-loop replay RMSE {summary['rmse_before_deg']:.3f} deg nominal -> "
          f"{summary['rmse_after_deg']:.3f} deg identified "
          f"({summary['improvement']:.1f}x); report: {run['report']}; optimiser log: "
          f"{run['optimizer_log']}")
    return 0


def _excite(args) -> int:
    from falcon_twin.experiments.sysid import run_excite

    path = run_excite(args.robot, Path(args.out) / "excitation.csv", backend=args.backend,
                      port=args.port, plant_params=args.plant,
                      link_delay=ms(args.link_delay_ms), episodes=args.episodes,
                      seed=args.seed, control_period=ms(args.control_period_ms),
                      progress=not args.quiet)
    print(f"wrote {path}")
    return 0

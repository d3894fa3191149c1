"""Benchmark of the lockstep co-simulation (firmware under simavr + MuJoCo plant).

Prints, for the bare lockstep (MCU running its idle loop and telemetry, plant stepping) and for
the HilBackend under a 200 Hz PWM command stream: emulated seconds per wall second (the
real-time factor) and the wall time per 1 ms slice, split into MuJoCo and the rest (pipe and
emulated MCU). ``--seconds S``: emulated seconds per figure (default 3).

    .venv/bin/python benchmarks/bench_hil.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
from benchrun import BenchRun, add_json_argument

from falcon_twin import FalconParams
from falcon_twin.backends.base import Command
from falcon_twin.backends.hil import CoSimulation, HilBackend


def bare(params: FalconParams, seconds: float) -> tuple[float, float]:
    with CoSimulation(params) as c:
        n = int(seconds / c.slice)
        t0 = time.perf_counter()
        for _ in range(n):
            c.step()
        wall = time.perf_counter() - t0
        t1 = time.perf_counter()
        for _ in range(n):
            mujoco.mj_step(c.model, c.data)
        physics = time.perf_counter() - t1
    return wall / n, physics / n


def backend(params: FalconParams, seconds: float) -> float:
    with HilBackend(params, mode="pwm", control_period=0.005) as robot:
        robot.home()
        t_emu = robot.cosim.time
        t0 = time.perf_counter()
        rng = np.random.default_rng(0)
        while robot.cosim.time - t_emu < seconds:
            robot.write(Command.pwm(rng.uniform(0.0, 0.1, 3)))
            robot.step()
        wall = time.perf_counter() - t0
        return (robot.cosim.time - t_emu) / wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="emulated s per figure")
    add_json_argument(ap, "hil")
    args = ap.parse_args(argv)
    seconds = args.seconds
    if not seconds > 0:
        ap.error(f"--seconds must be positive, got {seconds}")
    bench = BenchRun(__file__, argv)
    params = FalconParams.preset("original")
    per_slice, physics = bare(params, seconds)
    print(f"bare lockstep: {per_slice * 1e6:.0f} us per 1 ms slice "
          f"(MuJoCo {physics * 1e6:.0f} us, pipe + emulated MCU {(per_slice - physics) * 1e6:.0f}"
          f" us): real-time factor {1e-3 / per_slice:.2f}")
    rtf = backend(params, seconds)
    print(f"HilBackend, 200 Hz PWM commands over the emulated UART: real-time factor "
          f"{rtf:.2f}")
    bench.write(args.json, {
        "robot": params.name, "seconds": seconds, "clock": "wall",
        "bare": {"us_per_slice": per_slice * 1e6, "mujoco_us": physics * 1e6,
                 "pipe_mcu_us": (per_slice - physics) * 1e6,
                 "realtime_factor": 1e-3 / per_slice},
        "backend_pwm_200hz": {"realtime_factor": rtf}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: the cost of one control period below the controller, against the physics alone.

For the haptic PID's setting (optimized preset with quadrature encoders, 1 ms physics step,
1 kHz control, one physics step per period) it times, interleaved round by round in one run
(the machine is shared: each figure is CPU time of this process, the best round, and the
ratios compare figures of the same run):

- physics only: ``mujoco.mj_step`` in a plain Python loop, and MuJoCo's own C loop
  (``mujoco.rollout``, one thread, no Python per step);
- ``Plant.step(1)``: the plant core's period (encoders, truth, divergence check), compiled
  (``fast=True``) and the plain Python reference (``fast=False``);
- ``SimBackend.step()`` with the command held, and ``write`` + ``step`` with a new command
  every period (what a controller does), compiled and reference;
- ``Plant.step(1)`` under open-loop random PWM that slams the legs into their stops (+-15 %
  duty redrawn every 50 ms, the loops' worst case), with the plant's projection of the loops
  (the default) and without it (``loop_gate=None``): what the projection costs where it fires,
  and on how many periods it fires.

Goal (issue 13): the whole loop, controller and backend, at most 3x the physics' own time per
period; the backend alone should cost little more than ``mj_step``. Prints what that leaves
for the controller, and FAILED (exit 1) when ``SimBackend`` write + step (compiled) alone takes
the whole 3x, so that no controller could meet the goal.

    .venv/bin/python benchmarks/bench_plant.py [--steps 3000] [--rounds 7]
"""

from __future__ import annotations

import argparse
import sys
import time

import mujoco
import numpy as np
from benchrun import BenchRun, add_json_argument, goal
from mujoco import rollout

from falcon_twin import FalconParams
from falcon_twin.backends import Command, SimBackend
from falcon_twin.experiments.common import quadrature_encoders
from falcon_twin.plant import Plant

#: the whole loop's goal, in physics time per period (issue 13)
GOAL = 3.0


def _duties(n: int) -> np.ndarray:
    t = np.arange(n)[:, None] * 1e-3
    return 0.08 * np.sin(2 * np.pi * np.array([0.7, 1.1, 1.3]) * t)


def _slamming(n: int) -> np.ndarray:
    # +-15 % duty redrawn every 50 periods (50 ms), the same draws every round
    draws = np.random.default_rng(0).uniform(-0.15, 0.15, (-(-n // 50), 3))
    return np.repeat(draws, 50, axis=0)[:n]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000, help="periods per timed round")
    ap.add_argument("--rounds", type=int, default=7)
    add_json_argument(ap, "plant")
    args = ap.parse_args(argv)
    bench = BenchRun(__file__, argv)
    params = quadrature_encoders(FalconParams.preset("optimized"))
    n = args.steps
    duties = _duties(n)
    commands = [Command.pwm(u) for u in duties]

    physics = Plant(params)
    m, d = physics.model, physics.data
    plants = {fast: Plant(params, fast=fast) for fast in (True, False)}
    sims = {fast: SimBackend(params, fast=fast).open() for fast in (True, False)}
    slam = _slamming(n)
    slammed = {"on": Plant(params), "off": Plant(params, loop_gate=None)}
    state0 = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d, state0, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    ctrl = np.clip(duties, -1, 1)[None]
    runner = rollout.Rollout(nthread=1)

    def mj_loop():
        d.ctrl[:] = duties[0]
        for _ in range(n):
            mujoco.mj_step(m, d)

    def mj_rollout():
        runner.rollout(m, d, state0, ctrl, nstep=n)

    def plant_step(plant):
        def run():
            plant.write(duties[0])
            for _ in range(n):
                plant.step(1)
        return run

    def slam_step(plant):
        def run():
            for u in slam:
                plant.write(u)
                plant.step(1)
        return run

    def sim_step(sim):
        def run():
            sim.write(commands[0])
            for _ in range(n):
                sim.step()
        return run

    def sim_write_step(sim):
        def run():
            for c in commands:
                sim.write(c)
                sim.step()
        return run

    cases = {
        "mj_step, Python loop (physics only)": mj_loop,
        "mj_step, MuJoCo's C loop (rollout)": mj_rollout,
        "Plant.step, compiled": plant_step(plants[True]),
        "Plant.step, reference": plant_step(plants[False]),
        "SimBackend.step, compiled": sim_step(sims[True]),
        "SimBackend.step, reference": sim_step(sims[False]),
        "SimBackend write + step, compiled": sim_write_step(sims[True]),
        "SimBackend write + step, reference": sim_write_step(sims[False]),
        "Plant.step, slamming PWM, projecting": slam_step(slammed["on"]),
        "Plant.step, slamming PWM, plain": slam_step(slammed["off"]),
    }
    for run in cases.values():  # warm up (numba compiles the kernel on first use)
        run()
    best = dict.fromkeys(cases, np.inf)
    for _ in range(args.rounds):
        for plant in (physics, *plants.values(), *slammed.values()):
            plant.home()
        slammed["on"].loop_projections = 0
        for sim in sims.values():
            sim.home()
        for name, run in cases.items():
            t0 = time.process_time()  # CPU time: the machine is shared
            run()
            best[name] = min(best[name], (time.process_time() - t0) / n)
    runner.close()
    for sim in sims.values():
        sim.close()

    base = best["mj_step, Python loop (physics only)"]
    print(f"one control period (1 ms, one physics step; optimized preset, quadrature), CPU "
          f"time, best of {args.rounds} rounds of {n} periods:")
    print(f"  {'':38s} {'us/period':>9s} {'x real time':>11s} {'/ mj_step':>9s}")
    for name, t in best.items():
        print(f"  {name:38s} {t * 1e6:9.2f} {1e-3 / t:11.0f} {t / base:9.2f}")
    ratio = best["SimBackend write + step, compiled"] / base
    speedup = best["SimBackend write + step, reference"] / best["SimBackend write + step, compiled"]
    projected = slammed["on"].loop_projections / n  # of the last round
    slam_cost = (best["Plant.step, slamming PWM, projecting"]
                 / best["Plant.step, slamming PWM, plain"])
    print(f"  slamming PWM: the loop projection fired on {100 * projected:.1f} % of the periods "
          f"and the period cost {slam_cost:.2f}x the period without it")
    print(f"  SimBackend write + step: compiled {speedup:.1f}x faster than the reference; "
          f"{ratio:.2f}x the physics' own time, which leaves the controller "
          f"{(GOAL - ratio) * base * 1e6:.1f} us a period ({GOAL - ratio:.2f}x) for the "
          f"whole loop's {GOAL:g}x goal")
    bench.write(args.json, {
        "robot": params.name, "encoders": "quadrature", "period_s": 1e-3, "clock": "CPU",
        "rounds": args.rounds, "steps": n,
        "cases": [{"case": name, "us_per_period": t * 1e6, "realtime_factor": 1e-3 / t,
                   "over_mj_step": t / base} for name, t in best.items()],
        "compiled_over_reference": speedup, "controller_budget_us": (GOAL - ratio) * base * 1e6,
        "slamming_projected_fraction": projected, "slamming_projection_cost": slam_cost,
    }, [goal("SimBackend write + step, compiled, in mj_step periods", ratio, "<=", GOAL,
             "x mj_step", met=ratio < GOAL)])
    if ratio >= GOAL:
        print(f"FAILED: SimBackend write + step alone costs {ratio:.2f}x mj_step, the whole "
              f"loop's {GOAL:g}x goal")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

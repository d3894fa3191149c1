"""Benchmark: cost of one control period of each controller on the simulator, as ratios.

For each controller, measured in the same run (the machine is shared and noisy, so only the
ratios mean much):

* ``physics``: MuJoCo's own steps of one control period (``mj_step`` on the backend's model,
  the recorded duties as controls), the floor of any closed loop;
* ``update``: ``controller.update`` alone, replayed on the states of a recorded run, through
  the fast path (``fast``) and the plain reference code (``plain``, ``fast=False``; the
  position loop has no fast path);
* ``whole loop``: :func:`falcon_twin.control.run` on :class:`SimBackend` (update, write,
  backend step with its encoders and PWM stage, read, the run's records), fast path.

It prints the whole loop's real-time factor (goal: >= 25x for the haptic PID at 1 kHz with
quadrature encoders) and its cost in physics periods (goal: at most 3x). Times are CPU time of
this process (``time.process_time``: one core, whatever else the shared machine runs; the
wall clock of a loaded machine measures the other jobs). No test asserts these figures.
``--seconds S`` sets the simulated time per figure.
"""

import argparse
import sys
import time

import mujoco
import numpy as np
from benchrun import BenchRun, add_json_argument, goal

from falcon_twin import FalconParams, workspace
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import (
    HapticController,
    PositionLoop,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    run,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.experiments.common import quadrature_encoders

#: issue 13's goals for the haptic PID's whole loop: real-time factor, cost in physics periods
GOAL_REALTIME, GOAL_PHYSICS = 25.0, 3.0


def _record_states(robot, ctrl, n):
    """The states of a closed-loop run of ``n`` periods and the duties applied."""
    state = robot.home()
    ctrl.reset(state)
    states, duties = [], []
    for _ in range(n):
        states.append(state)
        duties.append(robot.write(ctrl.update(state)).value)
        state = robot.step()
    return states, np.array(duties)


def _replay(ctrl, states) -> float:
    """Seconds per ``update`` on the recorded states."""
    ctrl.reset(states[0])
    t0 = time.process_time()
    for s in states:
        ctrl.update(s)
    return (time.process_time() - t0) / len(states)


def _physics(robot, duties) -> float:
    """Seconds of MuJoCo's own steps per control period, on the backend's model."""
    m, d = robot.model, robot.data
    robot.home()
    sub = max(1, int(round(robot.control_period / m.opt.timestep)))
    t0 = time.process_time()
    for u in duties:
        d.ctrl[:3] = u
        for _ in range(sub):
            mujoco.mj_step(m, d)
    return (time.process_time() - t0) / len(duties)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="simulated s per figure")
    add_json_argument(ap, "control")
    args = ap.parse_args(argv)
    bench = BenchRun(__file__, argv)
    rows, goals = [], []
    p = quadrature_encoders(FalconParams.preset("optimized"))
    dt, seconds = 1e-3, args.seconds
    n = int(round(seconds / dt))
    traj = with_lead_in(thesis_ellipse(p), workspace.home_position(p), 1.0)
    makers = {
        "haptic PID (Fig 18)": lambda s, fast: HapticController(
            p, dt, traj, kp=200, kd=20, ki=2000, safety=s, fast=fast),
        "position loop (Fig 20)": lambda s, fast: PositionLoop(p, dt, traj, safety=s),
    }
    print(f"control period {dt * 1e3:g} ms, quadrature encoders, {seconds:g} s simulated "
          "per figure; CPU us per period")
    for name, make in makers.items():
        def fresh(fast=True, make=make):
            return make(SafetyLayer(p, SafetyConfig(fixture=default_fixture(p))), fast)

        with SimBackend(p, control_period=dt) as robot:
            run(robot, fresh(), min(seconds, 0.5))  # compile / load the kernels first
            states, duties = _record_states(robot, fresh(False), n)
            plain = _replay(fresh(False), states)
            fast = _replay(fresh(True), states)
            ctrl = fresh()  # (building it checks the fixture against the workspace: not timed)
            t0 = time.process_time()
            log = run(robot, ctrl, seconds)
            loop = (time.process_time() - t0) / len(log["time"])
            physics = _physics(robot, duties)
        has_fast = getattr(fresh(), "fast", False)
        update = (f"update fast {fast * 1e6:6.1f} plain {plain * 1e6:6.1f} "
                  f"({plain / fast:4.1f}x)" if has_fast else
                  f"update {plain * 1e6:6.1f} (no fast path)")
        print(f"  {name:<24} physics {physics * 1e6:6.1f}   {update}   whole loop "
              f"{loop * 1e6:6.1f} = {dt / loop:5.1f}x real time, {loop / physics:4.1f}x the "
              f"physics (physics alone {dt / physics:5.1f}x real time)")
        rows.append({"controller": name, "physics_us": physics * 1e6,
                     "update_fast_us": fast * 1e6 if has_fast else None,
                     "update_plain_us": plain * 1e6, "loop_us": loop * 1e6,
                     "realtime_factor": dt / loop, "physics_periods": loop / physics,
                     "physics_realtime_factor": dt / physics})
        if name.startswith("haptic PID"):
            goals += [goal(f"{name}, whole loop, real-time factor", dt / loop, ">=",
                           GOAL_REALTIME, "x real time"),
                      goal(f"{name}, whole loop, cost in physics periods", loop / physics,
                           "<=", GOAL_PHYSICS, "x the physics")]
    bench.write(args.json, {"control_period_s": dt, "encoders": "quadrature",
                            "robot": p.name, "seconds": seconds, "clock": "CPU",
                            "controllers": rows}, goals)
    return 0


if __name__ == "__main__":
    sys.exit(main())

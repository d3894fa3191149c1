"""Benchmark: cost of one control period of each controller, on the simulator.

Prints microseconds per period for ``controller.update`` alone (the state is replayed) and for
the whole loop (``run`` on ``SimBackend``: update, write, physics, encoders, read). No test
asserts these figures; the machine's load changes them.
"""

import sys
import time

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


def main(argv: list[str] | None = None) -> int:
    p = quadrature_encoders(FalconParams.preset("optimized"))
    dt, seconds = 1e-3, 3.0
    traj = with_lead_in(thesis_ellipse(p), workspace.home_position(p), 1.0)
    makers = {
        "haptic PID (Fig 18)": lambda s: HapticController(p, dt, traj, kp=200, kd=20, ki=2000,
                                                          safety=s),
        "position loop (Fig 20)": lambda s: PositionLoop(p, dt, traj, safety=s),
    }
    print(f"control period {dt * 1e3:g} ms, {seconds:g} s simulated per figure")
    for name, make in makers.items():
        with SimBackend(p, control_period=dt) as robot:
            ctrl = make(SafetyLayer(p, SafetyConfig(fixture=default_fixture(p))))
            t0 = time.perf_counter()
            log = run(robot, ctrl, seconds)
            loop = (time.perf_counter() - t0) / len(log["time"])
            state = robot.home()
            ctrl.reset(state)
            n = 2000
            t0 = time.perf_counter()
            for _ in range(n):
                ctrl.update(state)
            update = (time.perf_counter() - t0) / n
        print(f"  {name:<24} update {update * 1e6:7.1f} us   whole loop {loop * 1e6:7.1f} us "
              f"({dt / loop:5.2f}x real time)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

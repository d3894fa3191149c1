"""Benchmark of the simulator: physics steps per second of the closed-loop Falcon model, of the
same tree without its loops, and of Gymnasium's Reacher-v5 model, in one run, with the ratios;
then ``mujoco.rollout`` on 1 and 2 threads and the Python SimBackend loop.

Target (issue 3): the closed-loop model at >= 100x real time at a 1 ms step on one core.
Steps are timed with ``mujoco.rollout`` (C loop, no Python per step) on one thread, best of
``--repeats``; a plain Python ``mj_step`` loop is printed beside it (a quarter of the steps),
and the Python loops of Reacher-v5's ``env.step`` (a quarter) and of ``SimBackend.step`` (a
tenth). Wall time depends on what else runs on the machine: CPU time of the process is printed
too.

    .venv/bin/python benchmarks/bench_sim.py [--robot original] [--steps 20000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np
from benchrun import BenchRun, add_json_argument, goal
from mujoco import rollout

from falcon_twin import dynamics
from falcon_twin.backends import Command, SimBackend
from falcon_twin.cli.common import add_robot_argument
from falcon_twin.control import drive
from falcon_twin.model import build, names
from falcon_twin.params import FalconParams
from falcon_twin.workspace import home_position


def _initial_state(model: mujoco.MjModel, key: int | None) -> np.ndarray:
    data = mujoco.MjData(model)
    if key is None:
        mujoco.mj_resetData(model, data)
    else:
        mujoco.mj_resetDataKeyframe(model, data, key)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    return state


def _controls(model: mujoco.MjModel, nstep: int, base: np.ndarray, amp: float) -> np.ndarray:
    """Smooth open-loop controls: ``base`` plus sines of different frequencies per actuator."""
    t = np.arange(nstep)[:, None] * model.opt.timestep
    freq = 0.5 + np.arange(model.nu)[None, :] * 0.37
    ctrl = base[None, :] + amp * np.sin(2 * np.pi * freq * t)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    return np.clip(ctrl, lo, hi)


def rollout_rate(model, key, ctrl, nbatch=1, nthread=1, repeats=3) -> tuple[float, float]:
    """Total physics steps per second of ``nbatch`` rollouts over ``nthread`` threads:
    ``(per wall second, per CPU second of this process)``, best of ``repeats``."""
    state0 = np.tile(_initial_state(model, key), (nbatch, 1))
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    nstep = ctrl.shape[0]
    best, best_cpu = np.inf, np.inf
    with rollout.Rollout(nthread=nthread) as runner:
        for _ in range(repeats):
            t, c = time.perf_counter(), time.process_time()
            runner.rollout([model] * nbatch, datas, state0, ctrl[None].repeat(nbatch, 0),
                           nstep=nstep)
            best = min(best, time.perf_counter() - t)
            best_cpu = min(best_cpu, time.process_time() - c)
    return nbatch * nstep / best, nbatch * nstep / max(best_cpu, 1e-9)


def python_loop_rate(model, key, ctrl, repeats=3) -> float:
    """Physics steps per second of a plain Python ``mj_step`` loop (one thread)."""
    data = mujoco.MjData(model)
    best = np.inf
    for _ in range(repeats):
        if key is None:
            mujoco.mj_resetData(model, data)
        else:
            mujoco.mj_resetDataKeyframe(model, data, key)
        t = time.perf_counter()
        for u in ctrl:
            data.ctrl[:] = u
            mujoco.mj_step(model, data)
        best = min(best, time.perf_counter() - t)
    return len(ctrl) / best


def reacher_model() -> tuple[mujoco.MjModel, str]:
    try:
        import gymnasium as gym

        env = gym.make("Reacher-v5")
    except Exception as exc:  # noqa: BLE001 - report any missing piece, with the install hint
        raise RuntimeError(
            f"Gymnasium's Reacher-v5 is not available ({exc}); install gymnasium[mujoco]"
        ) from None
    model = env.unwrapped.model
    env.close()
    return model, "Reacher-v5"


def env_step_rate(n: int = 5000) -> float:
    import gymnasium as gym

    env = gym.make("Reacher-v5")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (n, 2)).astype(np.float32)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    rate = n / (time.perf_counter() - t)
    env.close()
    return rate


def backend_rate(params: FalconParams, n: int = 2000) -> float:
    with SimBackend(params) as sim:
        sim.write(Command.pwm(np.zeros(3)))
        t = time.perf_counter()
        for _ in range(n):
            sim.step()
        return n / (time.perf_counter() - t)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_robot_argument(ap)
    ap.add_argument("--steps", type=int, default=20000, help="steps per timed rollout")
    ap.add_argument("--repeats", type=int, default=3)
    add_json_argument(ap, "sim")
    args = ap.parse_args(argv)
    bench = BenchRun(__file__, argv)
    params = args.robot
    cpu0 = time.process_time()

    # Hold the robot near home: eq 42's gravity torques through the inverse motor model,
    # plus slow sines of +-0.05 duty, so the loops work under load and in motion.
    hold = drive.torque_to_duty(params, dynamics.gravity(params, xyz=home_position(params)),
                                np.zeros(3))
    closed = build(params).compile()
    tree = build(params, loops=False).compile()
    reacher, reacher_name = reacher_model()
    key = closed.key(names.HOME_KEY).id
    rows = []
    for label, model, k, base, amp in (
        ("Falcon, closed loops", closed, key, hold, 0.05),
        ("Falcon tree, no loops", tree, tree.key(names.HOME_KEY).id, hold, 0.05),
        (reacher_name, reacher, None, np.zeros(reacher.nu), 0.5),
    ):
        ctrl = _controls(model, args.steps, base, amp)
        rate, cpu_rate = rollout_rate(model, k, ctrl, repeats=args.repeats)
        py = python_loop_rate(model, k, ctrl[: args.steps // 4], repeats=args.repeats)
        rows.append({
            "model": label, "nv": int(model.nv), "neq": int(model.neq),
            "timestep": float(model.opt.timestep), "steps_per_s": rate,
            "steps_per_cpu_s": cpu_rate, "python_loop_steps_per_s": py,
            "realtime_factor": rate * model.opt.timestep,
            "realtime_factor_cpu": cpu_rate * model.opt.timestep,
        })

    print(f"physics steps per second, one thread ({params.name}, "
          f"{args.steps} steps, best of {args.repeats}, os.cpu_count() = {os.cpu_count()}):")
    print(f"  {'model':24s} {'nv':>3s} {'neq':>3s} {'dt ms':>6s} {'rollout':>10s} "
          f"{'per CPU s':>10s} {'py loop':>10s} {'x real time':>11s} {'(CPU)':>7s}")
    for r in rows:
        print(f"  {r['model']:24s} {r['nv']:3d} {r['neq']:3d} {r['timestep'] * 1e3:6.2f} "
              f"{r['steps_per_s']:10.0f} {r['steps_per_cpu_s']:10.0f} "
              f"{r['python_loop_steps_per_s']:10.0f} {r['realtime_factor']:11.1f} "
              f"{r['realtime_factor_cpu']:7.1f}")
    c, t, g = (r["steps_per_cpu_s"] for r in rows)
    ratios = {"closed/tree": c / t, "closed/reacher": c / g}
    print(f"  ratios (per CPU second and physics step): closed/tree {ratios['closed/tree']:.2f}, "
          f"closed/Reacher-v5 {ratios['closed/reacher']:.2f}")
    wall, cpu_rt = rows[0]["realtime_factor"], rows[0]["realtime_factor_cpu"]
    print(f"  target >= 100x real time at 1 ms on one core: {wall:.0f}x wall, {cpu_rt:.0f}x per "
          f"CPU second -> {'met' if cpu_rt >= 100 else 'NOT met'} (per CPU second; wall time "
          "shares the cores with whatever else runs)")

    ctrl = _controls(closed, args.steps // 4, hold, 0.05)
    one, _ = rollout_rate(closed, key, ctrl, nbatch=8, nthread=1, repeats=args.repeats)
    two, _ = rollout_rate(closed, key, ctrl, nbatch=8, nthread=2, repeats=args.repeats)
    print(f"mujoco.rollout, closed-loop model, 8 rollouts of {args.steps // 4} steps (wall): "
          f"1 thread {one:.0f} steps/s, 2 threads {two:.0f} steps/s, scaling {two / one:.2f}x; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    env_rate = env_step_rate(max(1, args.steps // 4))
    backend = backend_rate(params, max(1, args.steps // 10))
    print(f"Python loops: Reacher-v5 env.step {env_rate:.0f}/s (2 physics steps each); "
          f"SimBackend.step (1 ms period) {backend:.0f}/s = {backend * 1e-3:.1f}x real time")
    cpu = time.process_time() - cpu0
    print(f"CPU time of this run {cpu:.1f} s")
    result = {"rows": rows, "ratios": ratios, "rollout_1_thread": one, "rollout_2_threads": two,
              "rollout_scaling": two / one, "reacher_env_steps_per_s": env_rate,
              "simbackend_steps_per_s": backend}
    result.update(robot=params.name, steps=args.steps, repeats=args.repeats, cpu_s=cpu)
    bench.write(args.json, result,
                [goal("closed-loop model, real-time factor per CPU second at 1 ms", cpu_rt,
                      ">=", 100.0, "x real time")])
    return result


if __name__ == "__main__":
    main()

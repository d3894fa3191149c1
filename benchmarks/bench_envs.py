"""Benchmark: env steps per second of FalconTwin/Track-v0 and of Gymnasium's Reacher-v5, in the
same run, and their ratio.

Both run single-threaded with random actions and reset on episode end, for ``--seconds`` of
wall time each (after a short warm-up). Track-v0 steps 5 physics steps of 1 ms per env step
(control period 5 ms) plus the encoder-based platform estimate and the reference; Reacher-v5
steps 2 physics steps of 10 ms. Reacher-v5 needs ``gymnasium[mujoco]`` (in the dev extra).

    .venv/bin/python benchmarks/bench_envs.py [--seconds 5] [--robot original]

``--gain-tuning`` measures GainTuning-v0 instead: evaluations per second of the plain loop
(before) and of the env, and of ``tune`` in one process and on a pool of ``--workers``
processes (:func:`gain_tuning_figures`):

    .venv/bin/python benchmarks/bench_envs.py --gain-tuning [--evaluations 6] [--workers 2]

The Track-v0 figures alternate the envs in ``--rounds`` rounds (the median of the per-round
ratios; the machine is shared) and add the plain path (``fast=False``, the code before the
compiled path). ``--vector N`` measures the batched env instead (:func:`vector_figures`):
env steps/s of ``TrackVecEnv(N)`` with random actions and NEXT_STEP autoreset, against the
physics-only limit ``cores x physics steps/s / physics steps per env step``, the physics rate
measured in the same rounds on one core (MuJoCo's ``mj_step`` through the compiled plant):

    .venv/bin/python benchmarks/bench_envs.py --vector 64 [--seconds 5] [--chunksize 0]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

# OpenMP threads that sleep while they wait (not spin): on a shared machine spinning threads
# take the cores the other robots' physics needs (measured here under load: twice the CPU
# time, slower than one thread). Set before numba starts its OpenMP pool; an explicit
# OMP_WAIT_POLICY wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium as gym  # noqa: E402

import falcon_twin.envs  # noqa: E402, F401  (registers FalconTwin/*)
from falcon_twin.cli.common import add_robot_argument  # noqa: E402


def steps_per_second(env: gym.Env, seconds: float, seed: int = 0) -> tuple[float, int]:
    """Random-action env steps per wall-clock second over about ``seconds`` s."""
    env.action_space.seed(seed)
    env.reset(seed=seed)
    for _ in range(20):  # warm-up
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    n, start = 0, time.perf_counter()
    while True:
        for _ in range(100):
            _, _, term, trunc, _ = env.step(env.action_space.sample())
            if term or trunc:
                env.reset()
        n += 100
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return n / elapsed, n


def track_figures(params, seconds: float, rounds: int = 5) -> dict:
    """Env steps/s of Track-v0 (compiled and plain path) and Reacher-v5, alternated over
    ``rounds`` rounds of ``seconds / rounds`` s each; medians and the median ratio. Also
    Track-v0's physics alone (its five ``mj_step`` per env step, compiled, nothing else) as
    env steps/s, and with the action sampling added (``bound``): the bound of the ratio for
    any implementation of Track-v0's step."""
    import statistics

    import numpy as np

    envs = {"track": gym.make("FalconTwin/Track-v0", params=params),
            "plain": gym.make("FalconTwin/Track-v0", params=params, fast=False),
            "reacher": gym.make("Reacher-v5")}
    rates = {k: [] for k in envs}
    rates["physics"], rates["bound"], rates["sample_s"] = [], [], []
    plant = envs["track"].unwrapped._robots.plant
    space = envs["track"].action_space
    duty = np.full((1, 3), 0.05)
    try:
        for _ in range(rounds):
            for key, env in envs.items():
                rates[key].append(steps_per_second(env, seconds / rounds)[0])
            plant.home()
            k, start = 0, time.perf_counter()
            while time.perf_counter() - start < 0.2 * seconds / rounds:
                plant.step(duty, 1000)  # Track-v0's physics alone, 1000 mj_step per call
                k += 1000
            rates["physics"].append(k / (time.perf_counter() - start) / 5)
            k, start = 0, time.perf_counter()
            while time.perf_counter() - start < 0.05 * seconds / rounds:
                for _ in range(100):  # the random action each env step samples first
                    space.sample()
                k += 100
            rates["sample_s"].append((time.perf_counter() - start) / k)
            # the fastest a random-action loop with this physics can run: physics + sampling
            rates["bound"].append(1.0 / (1.0 / rates["physics"][-1] + rates["sample_s"][-1]))
    finally:
        for env in envs.values():
            env.close()
    out = {k: statistics.median(v) for k, v in rates.items()}
    out["physics_ratio"] = statistics.median(
        p / r for p, r in zip(rates["physics"], rates["reacher"], strict=True))
    out["bound_ratio"] = statistics.median(
        b / r for b, r in zip(rates["bound"], rates["reacher"], strict=True))
    out["ratio"] = statistics.median(t / r for t, r in zip(rates["track"], rates["reacher"],
                                                           strict=True))
    out["ratios"] = [t / r for t, r in zip(rates["track"], rates["reacher"], strict=True)]
    return out


def vector_figures(n: int, seconds: float, params=None, rounds: int = 3,
                   seed: int = 0, chunksize: int = 0) -> dict:
    """Env steps/s of ``TrackVecEnv(n, chunksize=chunksize)`` (random actions, NEXT_STEP
    autoreset) and the physics-only limit in the same rounds: ``cores * physics_rate /
    substeps`` with ``physics_rate`` the mj_step/s of one robot on one core (the compiled
    plant stepping 1000 physics steps per call, mid-motion) and ``cores`` numba's thread
    count. Also the plant alone (all ``n`` robots' physics on the threads, no env) as a
    diagnostic."""
    import statistics

    import numba
    import numpy as np

    from falcon_twin.envs.track_vec import TrackVecEnv
    from falcon_twin.plant.batch import BatchPlant

    env = TrackVecEnv(n, params=params, chunksize=chunksize)
    substeps = env.robots.substeps
    one = BatchPlant(env.params, 1, parallel=False)
    many = BatchPlant(env.params, n)
    duty = np.random.default_rng(seed).uniform(-0.2, 0.2, (n, 3))
    env.action_space.seed(seed)
    env.reset(seed=seed)
    one.step(duty[:1], 10)
    many.step(duty, substeps)
    for _ in range(20):
        env.step(env.action_space.sample())
    physics, vec, plant, resets, cpu, cpu_physics = [], [], [], [], [], []
    try:
        for _ in range(rounds):
            one.home()
            k, start, c0 = 0, time.perf_counter(), time.thread_time()
            while time.perf_counter() - start < 0.3 * seconds / rounds:
                one.step(duty[:1], 1000)
                k += 1000
            physics.append(k / (time.perf_counter() - start))
            cpu_physics.append((time.thread_time() - c0) / k * substeps)
            many.home()
            k, start = 0, time.perf_counter()
            while time.perf_counter() - start < 0.3 * seconds / rounds:
                many.step(duty, substeps)
                k += n
            plant.append(k / (time.perf_counter() - start))
            k, ended, start, c0 = 0, 0, time.perf_counter(), time.process_time()
            while time.perf_counter() - start < seconds / rounds:
                _, _, term, trunc, _ = env.step(env.action_space.sample())
                ended += int(np.count_nonzero(term | trunc))
                k += n
            vec.append(k / (time.perf_counter() - start))
            cpu.append((time.process_time() - c0) / k)
            resets.append(ended / max(k, 1))
    finally:
        env.close()
    cores = numba.get_num_threads()
    rate = statistics.median(physics)
    limit = cores * rate / substeps
    return {"n": n, "cores": cores, "substeps": substeps, "physics_rate": rate,
            "limit": limit, "vec": statistics.median(vec), "plant": statistics.median(plant),
            "fraction": statistics.median(v / (cores * p / substeps)
                                          for v, p in zip(vec, physics, strict=True)),
            "episode_steps": 1.0 / max(statistics.median(resets), 1e-12),
            "cpu": statistics.median(cpu), "cpu_physics": statistics.median(cpu_physics),
            "load": os.getloadavg()[0], "chunksize": chunksize,
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "")}


def gain_tuning_figures(presets=("original", "optimized"), *, evaluations: int = 6,
                        repeats: int = 3, workers: int | None = None, segments: int = 3,
                        segment_duration: float = 2.0, seed: int = 0) -> dict:
    """Evaluations per second of GainTuning-v0 (one evaluation = the tuner's cost of one set
    of gains: ``segments`` segments of ``segment_duration`` s from ``reset(seed)``), in one
    run: one evaluation through the plain per-period loop with the fixture chosen per segment
    (the code before the fast path) and through the env, each ``repeats`` times alternately
    (median); then ``tune`` with ``evaluations`` evaluations per robot in this process and on
    a warm process pool of ``workers``, one robot alone and all ``presets`` side by side (as
    ``falcon-twin tune`` runs them). Histories on the pool are checked against the serial
    ones."""
    import statistics
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    from falcon_twin.envs import gains as gain_box
    from falcon_twin.envs.gain_tuning_v0 import run_segment_reference
    from falcon_twin.experiments.parallel import default_workers
    from falcon_twin.experiments.tune import process_pool, tune
    from falcon_twin.params import FalconParams

    workers = default_workers() if workers is None else workers
    g = gain_box.hand_tuned()
    a = gain_box.to_action(g).astype(np.float32)
    env = gym.make("FalconTwin/GainTuning-v0", preset=presets[0], segments=segments,
                   segment_duration=segment_duration)
    u = env.unwrapped

    def plain() -> float:  # the loop and the per-segment fixture of the code before
        total = 0.0
        for _, traj in u.segment_references(seed):
            u.backend.home()
            fig = run_segment_reference(
                u.backend, u.params, traj, gain_box.from_action(a), duration=segment_duration,
                force_limit=u.force_limit, gravity_compensation=u.gravity_compensation,
                max_error=u.max_error)
            total -= u.reward(fig)
        return total / segments

    def through_env() -> float:
        env.reset(seed=seed)
        return -sum(env.step(a)[1] for _ in range(segments)) / segments

    times: dict = {"plain": [], "env": [], "plain_cpu": [], "env_cpu": []}
    costs: dict = {}
    out: dict = {"load_start": os.getloadavg()[0]}
    try:
        through_env()  # warm-up
        for _ in range(repeats):
            for name, f in (("plain", plain), ("env", through_env)):
                t0, c0 = time.perf_counter(), time.process_time()
                costs[name] = f()
                times[name].append(time.perf_counter() - t0)
                times[name + "_cpu"].append(time.process_time() - c0)
    finally:
        env.close()
    out.update({name: 1.0 / statistics.median(v) for name, v in times.items()})
    out["same_cost"] = costs["plain"] == costs["env"]
    params = {name: FalconParams.preset(name) for name in presets}
    kw = dict(segments=segments, segment_duration=segment_duration, seed=seed,
              maxfev=evaluations + 1, progress=False)

    def timed(name, pool=None, **extra):  # (result, wall s, cores used: CPU s / wall s)
        t0, c0 = time.perf_counter(), _cpu_seconds(pool)
        res = tune(params[name], **kw, **extra)
        wall = time.perf_counter() - t0
        return res, wall, (_cpu_seconds(pool) - c0) / wall

    serial = {name: timed(name) for name in presets}
    t0 = time.perf_counter()
    pool = process_pool(workers)
    try:
        for name in presets:  # warm: the workers import and build their envs once
            tune(params[name], executor=pool, **{**kw, "maxfev": 2})
        out["pool_start_s"] = time.perf_counter() - t0
        alone = timed(presets[0], pool, executor=pool)
        t0, c0 = time.perf_counter(), _cpu_seconds(pool)
        with ThreadPoolExecutor(len(presets)) as threads:
            together = list(threads.map(lambda n: tune(params[n], executor=pool, **kw), presets))
        together_s = time.perf_counter() - t0
        out["cores_pool_all"] = (_cpu_seconds(pool) - c0) / together_s
    finally:
        pool.shutdown()
    n_all = sum(r.evaluations for r in together)
    out.update(
        workers=workers, evaluations=evaluations,
        tune_serial=serial[presets[0]][0].evaluations / serial[presets[0]][1],
        tune_pool=alone[0].evaluations / alone[1],
        cores_serial=serial[presets[0]][2], cores_pool=alone[2],
        tune_serial_all=n_all / sum(s for _, s, _ in serial.values()),
        tune_pool_all=n_all / together_s,
        load_end=os.getloadavg()[0],
        identical=(alone[0].history == serial[presets[0]][0].history
                   and all(r.history == serial[n][0].history
                           for n, r in zip(presets, together, strict=True))),
    )
    return out


def _cpu_seconds(pool=None) -> float:
    """CPU seconds used so far by this process and the worker processes of ``pool`` (read
    from /proc; NaN where it cannot be read). CPU s over wall s is the cores a run got: on a
    shared machine with the scheduler's autogroups, one session's processes share one slice."""
    total = time.process_time()
    for pid in list(getattr(pool, "_processes", None) or {}):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
        except (OSError, IndexError, ValueError):
            return float("nan")
    return total


def print_gain_tuning(f: dict, presets, segments: int, segment_duration: float) -> int:
    print(f"GainTuning-v0 evaluations/s ({presets[0]}; one evaluation = {segments} segments of "
          f"{segment_duration:g} s at 1 ms; load average {f['load_start']:.1f} -> "
          f"{f['load_end']:.1f} on {os.cpu_count()} cores):")
    rows = [
        ("one evaluation, plain loop (before)", f["plain"],
         f"per CPU s {f['plain_cpu']:.3f}"),
        ("one evaluation, env (fast loop)", f["env"],
         f"{f['env'] / f['plain']:.2f}x; per CPU s {f['env_cpu']:.3f}, "
         f"{f['env_cpu'] / f['plain_cpu']:.2f}x; same cost: {'yes' if f['same_cost'] else 'NO'}"),
        ("tune, this process", f["tune_serial"], f"got {f['cores_serial']:.2f} cores"),
        (f"tune, {f['workers']} worker processes", f["tune_pool"],
         f"{f['tune_pool'] / f['tune_serial']:.2f}x; got {f['cores_pool']:.2f} cores"),
        (f"tune {' + '.join(presets)}, this process", f["tune_serial_all"], ""),
        (f"tune {' + '.join(presets)} side by side, pool", f["tune_pool_all"],
         f"{f['tune_pool_all'] / f['tune_serial_all']:.2f}x; got {f['cores_pool_all']:.2f} "
         f"cores; {f['pool_start_s']:.1f} s of pool start and warm-up not counted"),
    ]
    width = max(len(r[0]) for r in rows)
    for label, rate, note in rows:
        print(f"  {label:<{width}}  {rate:6.3f}" + (f"  ({note})" if note else ""))
    if not (f["same_cost"] and f["identical"]):
        print("FAILED: the fast loop or the pool changed a result (cost or tuning history)")
        return 1
    print("  histories on the pool identical to the serial runs: yes")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="wall time per env")
    add_robot_argument(parser, role="robot of Track-v0")
    parser.add_argument("--gain-tuning", action="store_true",
                        help="instead: GainTuning-v0 evaluations/s (gain_tuning_figures)")
    parser.add_argument("--evaluations", type=int, default=6,
                        help="--gain-tuning: tuner evaluations per robot and run (default 6)")
    parser.add_argument("--workers", type=int, default=None,
                        help="--gain-tuning: pool processes (default one per core)")
    parser.add_argument("--rounds", type=int, default=5,
                        help="Track-v0 / Reacher-v5 rounds, alternated (default 5)")
    parser.add_argument("--vector", type=int, default=None, metavar="N",
                        help="instead: the batched env of N robots against the physics limit")
    parser.add_argument("--chunksize", type=int, default=0,
                        help="--vector: robots per chunk handed to a free thread (default 0: "
                             "numba's static split); OMP_WAIT_POLICY=ACTIVE in the "
                             "environment overrides the benchmark's PASSIVE")
    parser.add_argument("--json", default=None, metavar="FILE",
                        help="write the figures and their context here (default "
                             "results/bench_envs.json; with --vector "
                             "results/bench_envs_vector.json; with --gain-tuning "
                             "results/bench_envs_gain_tuning.json)")
    args = parser.parse_args(argv)
    # (imported here: tests load this file as a module without benchmarks/ on the path)
    from benchrun import BenchRun, goal

    bench = BenchRun(__file__, argv)
    mode = "vector" if args.vector is not None else "gain_tuning" if args.gain_tuning else ""
    path = args.json or f"results/bench_envs{'_' + mode if mode else ''}.json"
    if args.vector is not None:
        f = vector_figures(args.vector, args.seconds, args.robot, chunksize=args.chunksize)
        print(f"TrackVecEnv, {f['n']} robots ({args.robot.name}), random actions, NEXT_STEP "
              f"autoreset (an episode every {f['episode_steps']:.0f} env steps): "
              f"{f['vec']:,.0f} env steps/s")
        print(f"physics-only limit: {f['cores']} cores x {f['physics_rate']:,.0f} physics "
              f"steps/s / {f['substeps']} per env step = {f['limit']:,.0f} env steps/s")
        print(f"  the {f['n']} robots' physics alone (BatchPlant, both cores): "
              f"{f['plant']:,.0f} env steps/s ({f['plant'] / f['limit']:.0%} of the limit; "
              f"the env reaches {f['vec'] / f['plant']:.0%} of it)")
        print(f"CPU time per env step: {f['cpu'] * 1e6:.0f} us (all threads), of which the "
              f"physics' own {f['cpu_physics'] * 1e6:.0f} us ({f['substeps']} mj_step)")
        print(f"fraction of the limit: {f['fraction']:.0%} (goal >= 70 %; load average "
              f"{f['load']:.1f} on {os.cpu_count()} CPUs; chunksize {f['chunksize']}, "
              f"OMP_WAIT_POLICY {f['omp_wait_policy'] or 'unset'})")
        bench.write(path, {"robot": args.robot.name, "seconds": args.seconds, **f},
                    [goal("TrackVecEnv, fraction of the physics-only limit", f["fraction"],
                          ">=", 0.7)])
        if f["fraction"] < 0.7:
            print(f"FAILED: {f['fraction']:.0%} of the physics-only limit, below the 70 % goal")
            return 1
        return 0
    if args.gain_tuning:
        presets = ("original", "optimized")
        f = gain_tuning_figures(presets, evaluations=args.evaluations, workers=args.workers)
        rc = print_gain_tuning(f, presets, 3, 2.0)
        bench.write(path, {"presets": list(presets), "segments": 3, "segment_duration_s": 2.0,
                           **f})
        return rc

    try:
        gym.make("Reacher-v5").close()
    except (gym.error.DependencyNotInstalled, ImportError) as exc:
        print(f"Reacher-v5 unavailable: {exc} (pip install 'gymnasium[mujoco]')")
        return 1
    f = track_figures(args.robot, 3 * args.seconds, args.rounds)
    dt = 0.005
    print(f"Track-v0 ({args.robot.name}, {dt * 1e3:.0f} ms per step): {f['track']:,.0f} env "
          "steps/s, "
          f"real-time factor {f['track'] * dt:.1f} (plain path, fast=False: "
          f"{f['plain']:,.0f}; {f['track'] / f['plain']:.1f}x)")
    print(f"Reacher-v5 (20 ms per step): {f['reacher']:,.0f} env steps/s")
    print(f"ratio Track-v0 / Reacher-v5: {f['ratio']:.3f} (median of {args.rounds} alternated "
          f"rounds: {', '.join(f'{r:.2f}' for r in f['ratios'])})")
    print(f"Track-v0's physics alone (5 mj_step per env step, no sampling, no wrappers): "
          f"{f['physics']:,.0f} env steps/s, {f['physics_ratio']:.2f}x Reacher-v5's whole loop")
    print(f"bound of the ratio (Track-v0's physics plus its action sampling, "
          f"{f['sample_s'] * 1e6:.1f} us): {f['bound']:,.0f} env steps/s, "
          f"{f['bound_ratio']:.2f}x Reacher-v5's whole loop")
    bench.write(path, {"robot": args.robot.name, "seconds": args.seconds, "rounds": args.rounds,
                       "step_s": dt, **f},
                [goal("Track-v0 / Reacher-v5, env steps/s", f["ratio"], ">=", 1.0)])
    if f["ratio"] < 1.0:
        print(f"FAILED: ratio {f['ratio']:.2f}, below the 1.0 goal")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

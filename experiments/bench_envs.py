"""Benchmark: env steps per second of FalconTwin/Track-v0 and of Gymnasium's Reacher-v5, in the
same run, and their ratio.

Both run single-threaded with random actions and reset on episode end, for ``--seconds`` of
wall time each (after a short warm-up). Track-v0 steps 5 physics steps of 1 ms per env step
(control period 5 ms) plus the encoder-based platform estimate and the reference; Reacher-v5
steps 2 physics steps of 10 ms. Reacher-v5 needs ``gymnasium[mujoco]`` (in the dev extra).

    .venv/bin/python experiments/bench_envs.py [--seconds 5] [--preset original]
"""

from __future__ import annotations

import argparse
import sys
import time

import gymnasium as gym

import falcon_twin.envs  # noqa: F401  (registers FalconTwin/*)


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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="wall time per env")
    parser.add_argument("--preset", default="original", help="robot of Track-v0")
    args = parser.parse_args(argv)

    track = gym.make("FalconTwin/Track-v0", preset=args.preset)
    try:
        track_rate, track_n = steps_per_second(track, args.seconds)
    finally:
        track.close()
    try:
        reacher = gym.make("Reacher-v5")
    except (gym.error.DependencyNotInstalled, ImportError) as exc:
        print(f"Track-v0 ({args.preset}): {track_rate:,.0f} env steps/s ({track_n} steps)")
        print(f"Reacher-v5 unavailable: {exc} (pip install 'gymnasium[mujoco]')")
        return 1
    try:
        reacher_rate, reacher_n = steps_per_second(reacher, args.seconds)
    finally:
        reacher.close()
    dt = track.unwrapped.control_period
    print(f"Track-v0 ({args.preset}, {dt * 1e3:.0f} ms per step): {track_rate:,.0f} env steps/s "
          f"({track_n} steps), real-time factor {track_rate * dt:.1f}")
    print(f"Reacher-v5 (20 ms per step): {reacher_rate:,.0f} env steps/s ({reacher_n} steps)")
    print(f"ratio Track-v0 / Reacher-v5: {track_rate / reacher_rate:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

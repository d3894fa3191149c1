"""A short stable-baselines3 PPO run on FalconTwin/Track-v0; prints the learned policy's return
against the zero-action policy's on the same evaluation episodes.

Needs the optional extra ``rl`` (``pip install -e '.[rl]'``: stable-baselines3 and PyTorch);
without it the script says so and exits with status 2. Observations are normalised with
``VecNormalize`` (the raw ones mix radians, rad/s, metres and m/s); the evaluation reuses the
training statistics, frozen. The zero-action policy leaves the motors unpowered: gravity pulls
the platform off the reference until the episode ends.

    .venv/bin/python experiments/train_ppo.py [--timesteps 20000] [--robot original]
"""

from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np

import falcon_twin.envs  # noqa: F401  (registers FalconTwin/*)
from falcon_twin.cli.common import add_robot_argument

ENV_ID = "FalconTwin/Track-v0"


def episode_returns(policy, env_kwargs: dict, seeds, obs_filter=None) -> np.ndarray:
    """Undiscounted return of ``policy(obs) -> action`` on one episode per seed."""
    out = []
    for seed in seeds:
        env = gym.make(ENV_ID, **env_kwargs)
        obs, _ = env.reset(seed=int(seed))
        total, done = 0.0, False
        while not done:
            o = obs if obs_filter is None else obs_filter(obs)
            obs, r, term, trunc, _ = env.step(policy(o))
            total += r
            done = term or trunc
        env.close()
        out.append(total)
    return np.array(out)


def train(timesteps: int, env_kwargs: dict, seed: int = 0, n_envs: int = 2):
    """PPO on ``n_envs`` synchronous copies of Track-v0; returns ``(model, vecnormalize)``."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)  # a small MLP: more threads only contend with the simulation

    venv = make_vec_env(ENV_ID, n_envs=n_envs, seed=seed, env_kwargs=env_kwargs)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=True, clip_obs=10.0)
    model = PPO("MlpPolicy", venv, n_steps=512, batch_size=128, learning_rate=3e-4,
                gamma=0.99, seed=seed, verbose=0, device="cpu")
    model.learn(total_timesteps=timesteps, progress_bar=False)
    venv.training = False
    return model, venv


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=20000, help="PPO env steps")
    add_robot_argument(parser)
    parser.add_argument("--duration", type=float, default=1.0, help="s per episode")
    parser.add_argument("--episodes", type=int, default=5, help="evaluation episodes")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        print("train_ppo needs stable-baselines3: pip install -e '.[rl]'", file=sys.stderr)
        return 2
    env_kwargs = {"params": args.robot, "duration": args.duration}
    model, venv = train(args.timesteps, env_kwargs, seed=args.seed)
    seeds = 10_000 + np.arange(args.episodes)  # evaluation episodes unseen in training

    def learned(obs):
        action, _ = model.predict(obs, deterministic=True)
        return action

    learned_ret = episode_returns(learned, env_kwargs, seeds, obs_filter=venv.normalize_obs)
    zero_ret = episode_returns(lambda obs: np.zeros(3, dtype=np.float32), env_kwargs, seeds)
    print(f"PPO on {ENV_ID} ({args.robot.name}, {args.duration} s episodes), "
          f"{args.timesteps} training steps")
    print(f"  learned policy return: {learned_ret.mean():9.1f} +- {learned_ret.std():.1f} "
          f"over {args.episodes} episodes")
    print(f"  zero-action return:    {zero_ret.mean():9.1f} +- {zero_ret.std():.1f}")
    print(f"  learned - zero:        {learned_ret.mean() - zero_ret.mean():9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

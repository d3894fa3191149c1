"""Record reference episodes of FalconTwin/Track-v0 into ``track_v0_episodes.npz``.

Recorded on the plain implementation (SimBackend + PlatformEstimator + per-step reference
calls, commit 46ee3c2; ``fast=False`` when re-recorded); ``tests/test_envs_vec.py`` replays
the stored actions on both paths and compares observations and rewards. The file keeps the
fingerprint of the generated model it was recorded on (:func:`model_fingerprint`); after an
intended change of the model or of MuJoCo, record again with this script. Episodes: random
actions (they end early, as in the benchmark) and a Cartesian PD with gravity compensation (it
tracks the whole duration), over the three families and both encoders.

    .venv/bin/python tests/data/record_track_v0.py
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import falcon_twin.envs  # noqa: F401
from falcon_twin import FalconParams
from falcon_twin.control import drive
from falcon_twin.model import build
from falcon_twin.pointkin import PointKinematics

OUT = Path(__file__).with_name("track_v0_episodes.npz")

CASES = [  # (name, seed, env kwargs, reset options, policy)
    ("random_mixed", 3, {}, None, "random"),
    ("random_single", 11, {"encoder": "single"}, None, "random"),
    ("pd_ellipse", 5, {"duration": 1.0}, {"family": "ellipse"}, "pd"),
    ("pd_random", 6, {"duration": 1.0}, {"family": "random"}, "pd"),
    ("pd_p2p_single", 7, {"duration": 1.0, "encoder": "single", "duty_limit": 0.6},
     {"family": "point_to_point"}, "pd"),
]


def model_fingerprint() -> str:
    """Hash of MuJoCo's version and the generated MJCF of the preset the episodes use."""
    xml = build(FalconParams.preset("original")).to_xml()
    return hashlib.sha256((mujoco.__version__ + xml).encode()).hexdigest()[:16]


def _pd(env, obs, rng):
    u = env.unwrapped
    kin = PointKinematics(u.params)
    th_dot, x, x_ref, v_ref = obs[3:6], obs[6:9], obs[9:12], obs[12:15]
    J = kin.jacobian(x.astype(float))
    g = kin.gravity(x.astype(float))
    if J is None or g is None:
        return rng.uniform(-1, 1, 3).astype(np.float32)
    v = J @ th_dot
    f = 400.0 * (x_ref - x) + 8.0 * (v_ref - v)  # N
    tau = g + J.T @ f
    duty = drive.torque_to_duty(u.params, tau, th_dot.astype(float)) / u.duty_limit
    return np.clip(duty + 0.05 * rng.standard_normal(3), -1, 1).astype(np.float32)


def record(name, seed, kwargs, options, policy):
    env = gym.make("FalconTwin/Track-v0", fast=False, **kwargs)
    rng = np.random.default_rng(seed + 1000)
    obs, info = env.reset(seed=seed, options=options)
    observations, actions, rewards, errors = [obs], [], [], [info["error"]]
    term = trunc = False
    while not (term or trunc):
        a = rng.uniform(-1, 1, 3).astype(np.float32) if policy == "random" else \
            _pd(env, obs, rng)
        obs, r, term, trunc, info = env.step(a)
        observations.append(obs)
        actions.append(a)
        rewards.append(r)
        errors.append(info["error"])
    env.close()
    return {
        f"{name}/obs": np.array(observations, dtype=np.float32),
        f"{name}/actions": np.array(actions, dtype=np.float32),
        f"{name}/rewards": np.array(rewards),
        f"{name}/errors": np.array(errors),
        f"{name}/end": np.array([term, trunc]),
        f"{name}/family": np.array(info["family"]),
    }


def main() -> None:
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=Path(__file__).parent).stdout.strip()
    arrays = {}
    meta = []
    for name, seed, kwargs, options, policy in CASES:
        arrays.update(record(name, seed, kwargs, options, policy))
        meta.append({"name": name, "seed": seed, "kwargs": kwargs, "options": options,
                     "policy": policy})
        print(name, len(arrays[f"{name}/actions"]), "steps", arrays[f"{name}/end"],
              arrays[f"{name}/family"])
    arrays["meta"] = np.array(json.dumps({"commit": commit, "model": model_fingerprint(),
                                          "cases": meta}))
    np.savez_compressed(OUT, **arrays)
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes)")


if __name__ == "__main__":
    main()

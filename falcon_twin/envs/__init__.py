"""Gymnasium environments of the simulated Falcon, registered when this package is imported.

======================== ===================================================================
id                       what it is
======================== ===================================================================
``FalconTwin/Track-v0``  per-step motor commands along a reference path
                         (:mod:`falcon_twin.envs.track_v0`); ``gym.make_vec(...,
                         vectorization_mode="vector_entry_point")`` steps ``num_envs``
                         robots per call (:mod:`falcon_twin.envs.track_vec`)
``FalconTwin/GainTuning-v0``  PID gains of the Fig 18 force controller, one trajectory
                         segment per step (:mod:`falcon_twin.envs.gain_tuning_v0`)
======================== ===================================================================

Entry points are strings, so importing this package loads neither MuJoCo nor the envs.
Rendering (``render_mode="rgb_array"``) uses MuJoCo's offscreen renderer; without a display
this package sets ``MUJOCO_GL=egl`` unless ``MUJOCO_GL`` is already set (``osmesa`` is the
software alternative).
The same tracking task as a ``dm_env`` environment: :func:`falcon_twin.envs.dm_tracking.load`;
the task both run is defined once, in :mod:`falcon_twin.envs.tracking`. Track-v0 is registered
with ``max_episode_steps=400`` (its default 2 s at 5 ms), so ``gym.make`` wraps it in
``TimeLimit`` as Gymnasium's MuJoCo envs are.
"""

from __future__ import annotations

import os

import gymnasium as gym

# Headless rendering: MuJoCo picks its GL backend when it is imported; without a display the
# default (GLFW) cannot open a context, EGL can. An explicit MUJOCO_GL always wins.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

__all__ = ["ENV_IDS", "register_envs"]

ENV_IDS = ("FalconTwin/Track-v0", "FalconTwin/GainTuning-v0")

_ENTRY_POINTS = {
    "FalconTwin/Track-v0": "falcon_twin.envs.track_v0:TrackEnv",
    "FalconTwin/GainTuning-v0": "falcon_twin.envs.gain_tuning_v0:GainTuningEnv",
}


#: vector envs that step many robots per call (``gym.make_vec(..., vectorization_mode=
#: "vector_entry_point")``)
_VECTOR_ENTRY_POINTS = {
    "FalconTwin/Track-v0": "falcon_twin.envs.track_vec:TrackVecEnv",
}

#: ``TimeLimit`` of ``gym.make`` (as Gymnasium registers its MuJoCo envs): Track-v0's default
#: episode, 2 s at 5 ms (:data:`falcon_twin.envs.tracking.MAX_EPISODE_STEPS`, written out here
#: so that registering imports no env; tests/test_envs.py checks the two agree). GainTuning-v0
#: truncates itself after ``segments`` steps.
_MAX_EPISODE_STEPS = {
    "FalconTwin/Track-v0": 400,
}


def register_envs() -> None:
    """Register the ids of :data:`ENV_IDS` with Gymnasium (idempotent)."""
    for env_id, entry_point in _ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point,
                         vector_entry_point=_VECTOR_ENTRY_POINTS.get(env_id),
                         max_episode_steps=_MAX_EPISODE_STEPS.get(env_id))


register_envs()

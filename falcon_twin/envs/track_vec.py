"""``FalconTwin/Track-v0`` for ``num_envs`` robots at once: a ``gymnasium.vector.VectorEnv``.

Every robot is a Track-v0 episode (:mod:`falcon_twin.envs.track_v0`: the same arguments,
spaces, reward, termination and references); one :meth:`TrackVecEnv.step` advances all of
them by one control period in one compiled parallel loop (:class:`~falcon_twin.envs.
track_fast.TrackRobots`: on numba's threads, robot after robot, the physics of its period,
then the encoders' velocity, the forward geometry, the reward and the observation; the
NEXT_STEP resets in the same loop). Robot ``i`` is exactly a ``TrackEnv`` given the same seed
and actions (``tests/test_envs_vec.py``).

Construct it with ``gym.make_vec("FalconTwin/Track-v0", num_envs=64,
vectorization_mode="vector_entry_point", **track_kwargs)`` or ``TrackVecEnv(64, ...)``.

Seeding as :class:`gymnasium.vector.SyncVectorEnv`: ``reset(seed=s)`` seeds robot ``i`` with
``s + i``, a list gives one seed per robot, None keeps (or, the first time, draws) each
robot's generator. ``options["family"]`` picks the family of the episodes reset by that call;
``options["reset_mask"]`` (bool ``(num_envs,)``) resets only those robots.

Autoreset as Gymnasium 1.x defines it (``autoreset_mode``, default
``AutoresetMode.NEXT_STEP``): in ``NEXT_STEP`` a robot whose episode ended is reset by the next
``step``, which ignores its action and returns its first observation with reward 0 and
``terminated = truncated = False``; in ``SAME_STEP`` it is reset in the step that ended it, the
returned observation is the new episode's first and ``info["final_obs"]``/``info["final_info"]``
hold the last ones (masked by ``info["_final_obs"]``); in ``DISABLED`` the caller resets ended
robots with ``reset(options={"reset_mask": ...})`` before stepping them again.

``info`` holds, per robot, the keys of Track-v0's info as arrays (``time`` s, ``family``,
``error`` and ``error_estimated`` m, ``platform_xyz`` and ``x_ref`` ``(num_envs, 3)`` m; after
a step the reward terms ``reward_error``, ``reward_effort``, ``reward_termination``), each
with its ``"_" + key`` mask, as ``SyncVectorEnv`` would gather them: all True, except the
reward terms' of the robots that a ``NEXT_STEP`` step reset (no reward of theirs, 0 there).

``max_episode_steps`` (which ``gym.make_vec`` passes from the registration, 400): each robot
is also truncated when it reaches that many steps, as ``gym.make`` wraps one Track-v0 in
``TimeLimit``; None: only the task's own truncation after ``duration``.

``threads``: numba threads (default: all cores, ``numba.config.NUMBA_NUM_THREADS``);
``chunksize``: robots per chunk handed to a free thread (0: numba's static split into equal
parts; a small chunk balances the threads when another job holds a core).
"""

from __future__ import annotations

import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from falcon_twin.envs.track_fast import FAST_BACKEND_KWARGS, REWARD_KEYS, TrackRobots
from falcon_twin.envs.track_v0 import track_settings

__all__ = ["TrackVecEnv"]

#: the keys of Track-v0's info, in its order; after a step also the reward terms
INFO_KEYS = ("time", "family", "error", "error_estimated", "platform_xyz", "x_ref",
             *REWARD_KEYS)
_N_PLAIN = len(INFO_KEYS) - len(REWARD_KEYS)
_REWARD_ROWS = slice(_N_PLAIN, None)  # the reward terms' rows of TrackVecEnv._masks


class TrackVecEnv(VectorEnv):
    """``num_envs`` Track-v0 robots stepped together (see the module docstring); the other
    keywords are those of :class:`~falcon_twin.envs.track_v0.TrackEnv` (no rendering)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, preset: str = "original", params_file=None, *,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP,
                 threads: int | None = None, chunksize: int = 0,
                 render_mode: str | None = None, max_episode_steps: int | None = None,
                 **kwargs) -> None:
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps is not None and not (
                isinstance(max_episode_steps, int | np.integer) and max_episode_steps >= 1):
            raise ValueError(f"max_episode_steps must be None or a positive integer, got "
                             f"{max_episode_steps!r}")
        if render_mode is not None:
            raise ValueError(f"TrackVecEnv does not render; render_mode must be None, got "
                             f"{render_mode!r} (render one robot with gym.make)")
        for ignored in ("width", "height", "fast"):
            kwargs.pop(ignored, None)
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of "
                             f"{[m.value for m in AutoresetMode]}, got {autoreset_mode!r}") \
                from None
        s = track_settings(preset, params_file, **kwargs)
        if not set(s.backend_kwargs) <= set(FAST_BACKEND_KWARGS):
            raise ValueError(f"TrackVecEnv runs backend keywords {list(FAST_BACKEND_KWARGS)} "
                             f"only, got {sorted(s.backend_kwargs)}")
        if threads is not None:
            if not 1 <= int(threads) <= numba.config.NUMBA_NUM_THREADS:
                raise ValueError(f"threads must be in 1..{numba.config.NUMBA_NUM_THREADS}, "
                                 f"got {threads!r}")
            threads = int(threads)
        self.settings = s
        self.num_envs = int(num_envs)
        self.params, self.family = s.params, s.family
        self.control_period, self.n_steps = s.control_period, s.n_steps
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.single_action_space = s.action_space
        self.single_observation_space = s.observation_space
        self.action_space = batch_space(s.action_space, self.num_envs)
        self.observation_space = batch_space(s.observation_space, self.num_envs)
        self.metadata = {**self.metadata, "autoreset_mode": mode,
                         "render_fps": int(round(1.0 / s.control_period))}
        self.autoreset_mode = mode
        self.render_mode = None
        self.robots = TrackRobots(s, self.num_envs, threads=threads, chunksize=chunksize,
                                  max_steps=self.max_episode_steps or 0)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._seeds: list[int | None] = [None] * self.num_envs
        self._ended = np.zeros(self.num_envs, dtype=bool)
        self._started = False
        # the info's masks ((9, num_envs), INFO_KEYS' order): True, but the reward terms' of
        # the robots that a NEXT_STEP step reset
        self._masks = np.ones((len(INFO_KEYS), self.num_envs), dtype=bool)

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed must be None, an int or {n} seeds, got {len(seeds)}")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.shape != (n,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array ({n},) with a "
                                 f"True, got {mask!r}")
        family = options.get("family", self.family)
        for i in np.flatnonzero(mask):
            self._reset_robot(int(i), seeds[i], family)
        self._ended[mask] = False
        self._started = True
        return self.robots.obs.copy(), self._infos()

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        rob = self.robots
        actions = np.asarray(actions, dtype=float)
        if actions.shape != (self.num_envs, 3):
            raise ValueError(f"actions must have shape ({self.num_envs}, 3), got "
                             f"{actions.shape}")
        infos = {}
        masks = self._masks
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            ended = self._ended
            if ended.any():  # reset in the batch kernel, beside the others' physics
                stepped = ~ended
                rob.step(actions, stepped, resets=[(i, self._rng(i), self.family)
                                                   for i in np.flatnonzero(ended).tolist()])
                masks[_REWARD_ROWS] = stepped  # no reward terms of the reset robots
            else:
                rob.step(actions)
                masks[_REWARD_ROWS] = True
        elif self.autoreset_mode == AutoresetMode.DISABLED:
            if self._ended.any():
                raise RuntimeError(
                    f"robots {np.flatnonzero(self._ended).tolist()} ended their episodes: "
                    "reset them (options={'reset_mask': ...}) before stepping "
                    "(autoreset_mode DISABLED)")
            rob.step(actions)
            masks[_REWARD_ROWS] = True
        else:  # SAME_STEP
            rob.step(actions)
            masks[_REWARD_ROWS] = True
            done = np.flatnonzero(rob.ended)
            if len(done):
                final_obs = np.empty(self.num_envs, dtype=object)
                final_info = np.empty(self.num_envs, dtype=object)
                for i in done:
                    final_obs[i] = rob.obs[i].copy()
                    final_info[i] = rob.info(int(i), rewards=True)
                for i in done:
                    self._reset_robot(int(i), None, self.family)
                mask = np.zeros(self.num_envs, dtype=bool)
                mask[done] = True
                infos = {"final_obs": final_obs, "_final_obs": mask,
                         "final_info": final_info, "_final_info": mask.copy()}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            self._ended[:] = False
        else:
            self._ended = rob.ended.copy()
        out = self._infos(rewards=True)
        if infos:
            out.update(infos)
        return (rob.obs.copy(), rob.reward.copy(), rob.terminated.copy(),
                rob.truncated.copy(), out)

    def close_extras(self, **kwargs) -> None:
        self.robots = None

    # -- helpers ------------------------------------------------------------------------
    @property
    def np_random_seed(self) -> tuple:
        """The seed of each robot's generator (-1 when it was drawn without one)."""
        return tuple(-1 if s is None else s for s in self._seeds)

    def _reset_robot(self, i: int, seed, family) -> None:
        self.robots.reset_robot(i, self._rng(i, seed), family)

    def _rng(self, i: int, seed=None) -> np.random.Generator:
        # robot i's generator: a new one for a seed (or the first time), else its own
        if seed is not None or self._rngs[i] is None:
            self._rngs[i], self._seeds[i] = seeding.np_random(seed)
        return self._rngs[i]

    def _infos(self, rewards: bool = False) -> dict:
        # Track-v0's info of every robot as SyncVectorEnv gathers it: each key's array (new
        # arrays: rows of one copy of the robots' info blocks) and its "_" mask (INFO_KEYS)
        rob = self.robots
        f, v, m = rob.info_scalars.copy(), rob.info_vectors.copy(), self._masks.copy()
        out = {"time": f[0], "_time": m[0], "family": rob.families.copy(), "_family": m[1],
               "error": f[1], "_error": m[2], "error_estimated": f[2],
               "_error_estimated": m[3], "platform_xyz": v[0], "_platform_xyz": m[4],
               "x_ref": v[1], "_x_ref": m[5]}
        if rewards:  # REWARD_KEYS
            out.update({"reward_error": f[3], "_reward_error": m[6],
                        "reward_effort": f[4], "_reward_effort": m[7],
                        "reward_termination": f[5], "_reward_termination": m[8]})
        return out

"""``FalconTwin/Track-v0``: per-step control of the simulated Falcon along a reference path.

The agent commands the three motors directly (PWM duty, as the Arduino prototype does, thesis
5.2) once per control period and is rewarded for keeping the platform on a reference drawn from
one of the families of :mod:`falcon_twin.envs.references`: the Fig 19 ellipse, random smooth
paths, point-to-point moves between biopsy targets. The physics is
:class:`~falcon_twin.backends.sim.SimBackend` (generated MJCF, DC motor law, encoder
quantisation); the observation holds only what the hardware also gives (encoder angles and
velocities and the position computed from them) plus the reference.

Action space ``Box(-1, 1, (3,), float32)``:

=====  ====================================  ==========  ================================
index  action                                range       unit
=====  ====================================  ==========  ================================
0-2    PWM duty of motors 1-3 over           [-1, 1]     fraction of ``duty_limit``
       ``duty_limit`` (``u = a duty_limit``)             (duty 1 = +30 V, thesis 5.2)
=====  ====================================  ==========  ================================

The task (observation, reward, termination, truncation, references) is
:mod:`falcon_twin.envs.tracking`'s, which the dm_env version shares; here it is wrapped in
Gymnasium's spaces and ``info``.

Observation space ``Box((15,), float32)``, SI units:

=====  ===================================================  =====================  ======
index  observation                                          range                  unit
=====  ===================================================  =====================  ======
0-2    theta1 of legs 1-3 from the encoder counts           theta1_range +- 0.1    rad
3-5    theta1_dot of legs 1-3 from the encoder counts       [-w_max, w_max]        rad/s
6-8    platform x, y, z by forward geometry of 0-2          [-R, R] x2, [-R, 2R]   m
9-11   reference x*, y*, z*                                 as 6-8                 m
12-14  reference rate x*_dot, y*_dot, z*_dot                [-v_max, v_max]        m/s
=====  ===================================================  =====================  ======

``w_max`` is twice the motor's no-load joint speed, ``R = a + b + 2d + |r - c|`` the reach,
``v_max = 1`` m/s; velocities are clipped into the box.

Reward per step, with ``e`` the distance (m) between the true platform position and the
reference, the sum of the terms that ``info`` holds (as Gymnasium's MuJoCo envs give
``reward_ctrl``): ``info["reward_error"] = -min(e, max_error) / error_scale``,
``info["reward_effort"] = -effort_weight * mean(a^2)`` and ``info["reward_termination"]``.
The episode ends (``terminated``) when ``e`` exceeds ``max_error`` or the simulation fails;
the remaining steps are then charged at the worst rate (``reward_termination``, 0 otherwise),
so ending early never pays. It is truncated after ``duration`` s (``n_steps`` steps, also when
the last step terminates). ``info`` also holds ``time`` (s), ``family``, ``error`` and
``error_estimated`` (m, the true and the estimated platform position against the reference),
``platform_xyz`` and ``x_ref`` (m).

Registered with ``max_episode_steps=400`` (:data:`~falcon_twin.envs.tracking.
MAX_EPISODE_STEPS`, the default 2 s at 5 ms), so ``gym.make`` wraps the env in ``TimeLimit``,
whose truncation at step 400 is the env's own with the default ``duration`` and
``control_period`` (``TimeLimit`` only sets ``truncated``; observations and rewards are the
env's). With a longer episode, give ``gym.make(..., max_episode_steps=round(duration /
control_period))``, or ``-1`` for no ``TimeLimit``; a shorter one truncates itself first.

Arguments: ``preset`` (robot preset) or ``params_file`` (TOML parameter file, wins), ``family``
(one of ``ellipse``, ``random``, ``point_to_point`` or ``mixed``: drawn per episode),
``duration`` (s), ``control_period`` (s), ``duty_limit``, ``error_scale`` (m),
``effort_weight``, ``max_error`` (m), ``render_mode`` (None or ``"rgb_array"``), ``width``,
``height``, ``encoder`` (SimBackend's encoder model: ``"quadrature"``, the default, an ideal
up/down counter at the robot's counts per turn, or ``"single"``, the prototype's single-channel
encoder whose direction follows the commanded sign, thesis 5.4), ``backend_kwargs`` (passed to
SimBackend; Track-v0 applies the duty as given, SimBackend's ``pwm="ideal"``, unless
``backend_kwargs`` say ``pwm="analogWrite"``, the board's 8-bit stage), ``fast`` (see below).
``reset(options={"family": ...})`` picks the family of one episode.

Two paths compute the same episodes. The plain path (``fast=False``) drives
:class:`~falcon_twin.backends.sim.SimBackend` through the Backend interface, estimates the
platform with :class:`~falcon_twin.control.controller.PlatformEstimator` and calls the reference
every step: the readable reference. The compiled path (``fast=True``, the default whenever
``backend_kwargs`` hold only keywords it runs, :data:`~falcon_twin.envs.track_fast.
FAST_BACKEND_KWARGS`) steps the robot with :class:`~falcon_twin.envs.track_fast.TrackRobots`
(one numba call for the physics and encoders, one for the estimate, reward and observation);
``tests/test_envs_vec.py`` replays episodes recorded on the plain path and finds the same
observations and rewards. :class:`~falcon_twin.envs.track_vec.TrackVecEnv` runs ``n`` robots
on the same compiled path.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from falcon_twin import workspace
from falcon_twin.backends.base import BackendError, Command
from falcon_twin.control.controller import PlatformEstimator
from falcon_twin.envs import tracking
from falcon_twin.envs.base import OffscreenRenderer, make_sim, resolve_robot
from falcon_twin.envs.track_fast import FAST_BACKEND_KWARGS, TrackRobots
from falcon_twin.envs.tracking import TrackingSpec, tracking_spec

__all__ = ["TrackEnv", "TrackSettings", "track_settings"]

@dataclass(frozen=True)
class TrackSettings(TrackingSpec):
    """The checked arguments of a Track-v0 env: the tracking task (a
    :class:`~falcon_twin.envs.tracking.TrackingSpec`) with the simulator's keywords and the
    Gymnasium spaces."""

    backend_kwargs: dict
    action_space: spaces.Box
    observation_space: spaces.Box


def track_settings(preset="original", params_file=None, *, family=tracking.MIXED,
                   duration=tracking.DURATION, control_period=tracking.CONTROL_PERIOD,
                   duty_limit=tracking.DUTY_LIMIT, error_scale=tracking.ERROR_SCALE,
                   effort_weight=tracking.EFFORT_WEIGHT, max_error=tracking.MAX_ERROR,
                   encoder="quadrature", backend_kwargs=None, params=None) -> TrackSettings:
    """:class:`TrackSettings` of the arguments of :class:`TrackEnv` (``ValueError`` on bad
    ones)."""
    task = tracking_spec(resolve_robot(preset, params_file, params), family=family,
                         duration=duration, control_period=control_period,
                         duty_limit=duty_limit, error_scale=error_scale,
                         effort_weight=effort_weight, max_error=max_error)
    return TrackSettings(
        **{f.name: getattr(task, f.name) for f in fields(task)},
        backend_kwargs={"encoder": encoder, "pwm": "ideal", **(backend_kwargs or {})},
        action_space=spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32),
        observation_space=spaces.Box(task.obs_low.astype(np.float32),
                                     task.obs_high.astype(np.float32), dtype=np.float32))


class TrackEnv(gym.Env):
    """Per-step motor control along a reference; see the module docstring for the spaces."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        preset: str = "original",
        params_file: str | None = None,
        *,
        family: str = tracking.MIXED,
        duration: float = tracking.DURATION,
        control_period: float = tracking.CONTROL_PERIOD,
        duty_limit: float = tracking.DUTY_LIMIT,
        error_scale: float = tracking.ERROR_SCALE,
        effort_weight: float = tracking.EFFORT_WEIGHT,
        max_error: float = tracking.MAX_ERROR,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
        encoder: str = "quadrature",
        backend_kwargs: dict | None = None,
        params=None,
        fast: bool | None = None,
    ) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        s = track_settings(preset, params_file, family=family, duration=duration,
                           control_period=control_period, duty_limit=duty_limit,
                           error_scale=error_scale, effort_weight=effort_weight,
                           max_error=max_error, encoder=encoder,
                           backend_kwargs=backend_kwargs, params=params)
        self.settings = self.task = task = s
        self.params = task.params
        self.family = task.family
        self.duration = task.duration
        self.control_period = task.control_period
        self.duty_limit = task.duty_limit
        self.error_scale = task.error_scale
        self.effort_weight = task.effort_weight
        self.max_error = task.max_error
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.n_steps = task.n_steps
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_period))}
        self.action_space = s.action_space
        self.observation_space = s.observation_space

        compiled = (isinstance(s.backend_kwargs.get("encoder"), str)
                    and set(s.backend_kwargs) <= set(FAST_BACKEND_KWARGS))
        if fast and not compiled:
            raise ValueError(f"fast=True runs backend keywords {list(FAST_BACKEND_KWARGS)} "
                             f"only (a named encoder), got {sorted(s.backend_kwargs)}")
        self.fast = compiled if fast is None else bool(fast)
        self.backend = None
        self._robots: TrackRobots | None = None
        if self.fast:
            self._robots = TrackRobots(s, 1)
        else:
            self.backend = make_sim(self.params, self.control_period, **s.backend_kwargs)
        self.estimator = PlatformEstimator(self.params)
        self.reference = None
        self.episode_family: str | None = None
        self._renderer: OffscreenRenderer | None = None
        self._state = None
        self._k = 0

    # -- gymnasium API ------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        family = (options or {}).get("family", self.family)
        if self._robots is not None:
            return self._reset_fast(family)
        family = self.task.episode_family(self.np_random, family)
        state = self.backend.home()
        self.estimator = PlatformEstimator(self.params, workspace.home_position(self.params))
        start = self.estimator.update(state.theta1)
        self.reference = self.task.draw_reference(self.np_random, family, start)
        self.episode_family = family
        self._state, self._k = state, 0
        ref = self.reference(0.0)
        return self._observation(state, start, ref), self._info(state, start, ref)

    def step(self, action):
        if self.reference is None:
            raise RuntimeError("call reset() before step()")
        if self._robots is not None:
            return self._step_fast(action)
        a = np.clip(np.asarray(action, dtype=float).reshape(3), -1.0, 1.0)
        self.backend.write(Command.pwm(a * self.duty_limit))
        self._k += 1
        try:
            state = self.backend.step()
            failed = not (np.all(np.isfinite(state.theta1))
                          and np.all(np.isfinite(state.platform_xyz)))
        except BackendError:
            state, failed = self._state, True
        self._state = state
        x_est = self.estimator.update(state.theta1) if not failed else self.estimator.xyz
        ref = self.reference(self.task.time(self._k))
        info = self._info(state, x_est, ref)
        reward, r_error, r_effort, r_end, terminated, truncated = self.task.outcome(
            info["error"], failed, self._k, a)
        info.update(reward_error=r_error, reward_effort=r_effort, reward_termination=r_end)
        return (self._observation(state, x_est, ref), float(reward), bool(terminated),
                bool(truncated), info)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            home = self.reference(0.0)[0] if self.reference is not None else \
                self.estimator.xyz
            reach = self.params.a + self.params.b
            model = self.backend.model if self._robots is None else self._robots.plant.model
            self._renderer = OffscreenRenderer(model, self.width, self.height,
                                               lookat=0.5 * home, distance=3.0 * reach)
        data = self.backend.data if self._robots is None else self._robots.plant.datas[0]
        return self._renderer.render(data)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "backend", None) is not None:
            self.backend.close()

    # -- the compiled path ----------------------------------------------------------------
    def _reset_fast(self, family):
        rob = self._robots
        obs = rob.reset_robot(0, self.np_random, family).copy()
        self.reference, self.episode_family = rob.references[0], rob.families[0]
        self._k = 0
        return obs, rob.info(0)

    def _step_fast(self, action):
        rob = self._robots
        rob.step(np.asarray(action, dtype=float).reshape(1, 3))
        self._k = int(rob.k[0])
        return (rob.obs[0].copy(), float(rob.reward[0]), bool(rob.terminated[0]),
                bool(rob.truncated[0]), rob.info(0, rewards=True))

    # -- helpers ------------------------------------------------------------------------
    def _observation(self, state, x_est, ref) -> np.ndarray:
        x_ref, v_ref = ref
        obs = self.task.observation(state.theta1, state.theta1_dot, x_est, x_ref, v_ref)
        return obs.astype(np.float32)

    def _info(self, state, x_est, ref) -> dict:
        x_ref, _ = ref
        x_true = np.asarray(state.platform_xyz, dtype=float)
        return {
            "time": self.task.time(self._k),
            "family": self.episode_family,
            "error": float(np.linalg.norm(x_true - x_ref)),
            "error_estimated": float(np.linalg.norm(x_est - x_ref)),
            "platform_xyz": x_true.copy(),
            "x_ref": x_ref.copy(),
        }

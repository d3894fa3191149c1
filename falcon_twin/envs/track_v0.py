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
reference: ``-min(e, max_error) / error_scale - effort_weight * mean(a^2)``.
The episode ends (``terminated``) when ``e`` exceeds ``max_error`` or the simulation fails;
the remaining steps are then charged at the worst rate, so ending early never pays. It is
truncated after ``duration`` s.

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

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from falcon_twin import motor
from falcon_twin.backends.base import BackendError, Command
from falcon_twin.control.controller import PlatformEstimator
from falcon_twin.envs.base import OffscreenRenderer, make_sim, resolve_robot
from falcon_twin.envs.references import FAMILIES, make_reference
from falcon_twin.envs.track_fast import FAST_BACKEND_KWARGS, TrackRobots
from falcon_twin.params import FalconParams
from falcon_twin.workspace import home_position

__all__ = ["TrackEnv", "TrackSettings", "track_settings"]

_MIXED = "mixed"


@dataclass(frozen=True)
class TrackSettings:
    """The checked arguments of a Track-v0 env and what follows from them (spaces, bounds)."""

    params: FalconParams
    family: str
    duration: float
    control_period: float
    duty_limit: float
    error_scale: float
    effort_weight: float
    max_error: float
    n_steps: int
    backend_kwargs: dict
    action_space: spaces.Box
    observation_space: spaces.Box
    obs_low: np.ndarray
    obs_high: np.ndarray
    worst: float  # the reward of one step at the worst rate (termination charge)


def track_settings(preset="original", params_file=None, *, family=_MIXED, duration=2.0,
                   control_period=0.005, duty_limit=1.0, error_scale=0.01, effort_weight=0.05,
                   max_error=0.05, encoder="quadrature", backend_kwargs=None,
                   params=None) -> TrackSettings:
    """:class:`TrackSettings` of the arguments of :class:`TrackEnv` (``ValueError`` on bad
    ones)."""
    if family not in (*FAMILIES, _MIXED):
        raise ValueError(f"family must be one of {', '.join((*FAMILIES, _MIXED))}, "
                         f"got {family!r}")
    for name, value in (("duration", duration), ("control_period", control_period),
                        ("error_scale", error_scale), ("max_error", max_error)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    if not 0 < duty_limit <= 1:
        raise ValueError(f"duty_limit must lie in (0, 1], got {duty_limit!r}")
    if not effort_weight >= 0:
        raise ValueError(f"effort_weight must be non-negative, got {effort_weight!r}")
    p = resolve_robot(preset, params_file, params)
    reach = p.a + p.b + 2 * p.d + abs(p.r - p.c)
    w_max = 2.0 * motor.no_load_speed(p)
    lo_th, hi_th = p.theta1_range
    pos_lo, pos_hi = [-reach, -reach, -reach], [reach, reach, 2 * reach]
    low = np.array([lo_th - 0.1] * 3 + [-w_max] * 3 + pos_lo * 2 + [-1.0] * 3)
    high = np.array([hi_th + 0.1] * 3 + [w_max] * 3 + pos_hi * 2 + [1.0] * 3)
    return TrackSettings(
        params=p, family=family, duration=float(duration),
        control_period=float(control_period), duty_limit=float(duty_limit),
        error_scale=float(error_scale), effort_weight=float(effort_weight),
        max_error=float(max_error), n_steps=int(round(float(duration) / float(control_period))),
        backend_kwargs={"encoder": encoder, "pwm": "ideal", **(backend_kwargs or {})},
        action_space=spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32),
        observation_space=spaces.Box(low.astype(np.float32), high.astype(np.float32),
                                     dtype=np.float32),
        obs_low=low, obs_high=high,
        worst=float(max_error) / float(error_scale) + float(effort_weight))


class TrackEnv(gym.Env):
    """Per-step motor control along a reference; see the module docstring for the spaces."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        preset: str = "original",
        params_file: str | None = None,
        *,
        family: str = _MIXED,
        duration: float = 2.0,
        control_period: float = 0.005,
        duty_limit: float = 1.0,
        error_scale: float = 0.01,
        effort_weight: float = 0.05,
        max_error: float = 0.05,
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
        self.settings = s
        self.params = s.params
        self.family = s.family
        self.duration = s.duration
        self.control_period = s.control_period
        self.duty_limit = s.duty_limit
        self.error_scale = s.error_scale
        self.effort_weight = s.effort_weight
        self.max_error = s.max_error
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.n_steps = s.n_steps
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.control_period))}
        self.action_space = s.action_space
        self.observation_space = s.observation_space
        self._obs_low, self._obs_high = s.obs_low, s.obs_high
        self._worst = s.worst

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
        if family == _MIXED:
            family = FAMILIES[int(self.np_random.integers(len(FAMILIES)))]
        if family not in FAMILIES:
            raise ValueError(f"options['family'] must be one of {', '.join(FAMILIES)}, "
                             f"got {family!r}")
        state = self.backend.home()
        self.estimator = PlatformEstimator(self.params, self._start_guess(state))
        start = self.estimator.update(state.theta1)
        self.reference = make_reference(family, self.params, self.np_random, self.duration,
                                        start=start)
        self.episode_family = family
        self._state, self._k, self._t0 = state, 0, state.time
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
        ref = self.reference(self._time(state))
        info = self._info(state, x_est, ref)
        error = info["error"] if not failed else math.inf
        reward = -min(error, self.max_error) / self.error_scale
        reward -= self.effort_weight * float(np.mean(a**2))
        terminated = bool(failed or error > self.max_error)
        if terminated:
            reward -= self._worst * (self.n_steps - self._k)  # the rest at the worst rate
        truncated = bool(self._k >= self.n_steps and not terminated)
        return self._observation(state, x_est, ref), float(reward), terminated, truncated, info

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
        return obs, self._info_fast()

    def _step_fast(self, action):
        rob = self._robots
        rob.step(np.asarray(action, dtype=float).reshape(1, 3))
        self._k = int(rob.k[0])
        return (rob.obs[0].copy(), float(rob.reward[0]), bool(rob.terminated[0]),
                bool(rob.truncated[0]), self._info_fast())

    def _info_fast(self) -> dict:
        rob = self._robots
        return {
            "time": self._k * self.control_period,
            "family": self.episode_family,
            "error": float(rob.error[0]),
            "error_estimated": float(rob.error_estimated[0]),
            "platform_xyz": rob.x_true[0].copy(),
            "x_ref": rob.ref_x[0, self._k].copy(),
        }

    # -- helpers ------------------------------------------------------------------------
    def _start_guess(self, state) -> np.ndarray:
        return home_position(self.params)

    def _time(self, state) -> float:
        return self._k * self.control_period

    def _observation(self, state, x_est, ref) -> np.ndarray:
        x_ref, v_ref = ref
        obs = np.concatenate([state.theta1, state.theta1_dot, x_est, x_ref, v_ref])
        return np.clip(obs, self._obs_low, self._obs_high).astype(np.float32)

    def _info(self, state, x_est, ref) -> dict:
        x_ref, _ = ref
        x_true = np.asarray(state.platform_xyz, dtype=float)
        return {
            "time": self._time(state),
            "family": self.episode_family,
            "error": float(np.linalg.norm(x_true - x_ref)),
            "error_estimated": float(np.linalg.norm(x_est - x_ref)),
            "platform_xyz": x_true.copy(),
            "x_ref": x_ref.copy(),
        }

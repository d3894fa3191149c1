"""The tracking task of the Falcon environments, defined once: its arguments and their defaults,
the observation layout and bounds, the reward terms, termination, truncation and how a reference
is drawn. ``FalconTwin/Track-v0`` (:mod:`falcon_twin.envs.track_v0`, its plain and compiled
paths :mod:`falcon_twin.envs.track_fast`), the vector env :mod:`falcon_twin.envs.track_vec` and
the dm_env version :mod:`falcon_twin.envs.dm_tracking` all take the task from here, so they
cannot drift apart; they differ only in the framework around it (spaces or specs, ``info`` or
discounts, episode ends).

The agent commands the three motors' PWM duty, ``u = a duty_limit`` with the action ``a`` in
[-1, 1]^3 (thesis 5.2), once every ``control_period``; an episode lasts ``n_steps =
round(duration / control_period)`` steps, and step ``k`` (1 after the first action) ends at
``t = k control_period``, where the reference is read.

Observation ``(15,)``, SI, clipped into :attr:`TrackingSpec.obs_low` ..
:attr:`TrackingSpec.obs_high` (:data:`OBSERVATION_KEYS` in order, three values each):

=====  ====================  ===================================================  ======
index  key                   observation                                          unit
=====  ====================  ===================================================  ======
0-2    ``theta1``            theta1 of legs 1-3 from the encoder counts            rad
                             (bounds ``theta1_range +- 0.1``)
3-5    ``theta1_dot``        theta1_dot of legs 1-3 from the counts                rad/s
                             (``[-w_max, w_max]``)
6-8    ``platform``          platform x, y, z by forward geometry of 0-2           m
                             (``[-R, R] x2, [-R, 2R]``)
9-11   ``reference``         reference x*, y*, z* (as 6-8)                         m
12-14  ``reference_rate``    reference rate x*_dot, y*_dot, z*_dot                 m/s
                             (``[-v_max, v_max]``)
=====  ====================  ===================================================  ======

``w_max`` is twice the motor's no-load joint speed, ``R = a + b + 2d + |r - c|`` the reach,
``v_max = 1`` m/s.

Reward of step ``k``, with ``e`` the distance (m) between the true platform position and the
reference (``e = inf`` when the simulation failed), the sum of three terms (:func:`outcome`):

- ``reward_error = -min(e, max_error) / error_scale``
- ``reward_effort = -effort_weight * mean(a^2)``
- ``reward_termination = -worst * (n_steps - k)`` when the step terminates, else 0, with
  ``worst = max_error / error_scale + effort_weight`` the reward of a step at the worst rate:
  the remaining steps are charged at the worst rate, so ending early never pays.

The step terminates when the simulation failed or ``e > max_error``; it is truncated when
``k >= n_steps`` (as Gymnasium's ``TimeLimit`` truncates, also on a terminating last step).

References: the family of an episode is the task's ``family``, or drawn uniformly from
:data:`~falcon_twin.envs.references.FAMILIES` by the episode's generator when it is ``"mixed"``
(:meth:`TrackingSpec.episode_family`); the reference is then drawn from the same generator by
:func:`~falcon_twin.envs.references.make_reference`, starting at the robot's first estimate
(:meth:`TrackingSpec.draw_reference`; the compiled path draws the same references with
:class:`~falcon_twin.envs.references_fast.FastReferences`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from falcon_twin import motor
from falcon_twin.envs.references import FAMILIES, make_reference
from falcon_twin.params import FalconParams

__all__ = [
    "MIXED",
    "OBSERVATION_KEYS",
    "DURATION",
    "CONTROL_PERIOD",
    "DUTY_LIMIT",
    "ERROR_SCALE",
    "EFFORT_WEIGHT",
    "MAX_ERROR",
    "MAX_EPISODE_STEPS",
    "TrackingSpec",
    "tracking_spec",
    "outcome",
]

#: the family that draws one of :data:`~falcon_twin.envs.references.FAMILIES` per episode
MIXED = "mixed"
#: the observation's parts, three values each, in the order of the flat observation
OBSERVATION_KEYS = ("theta1", "theta1_dot", "platform", "reference", "reference_rate")
#: the defaults of the task's arguments: s, s, fraction of full duty, m, 1, m
DURATION = 2.0
CONTROL_PERIOD = 0.005
DUTY_LIMIT = 1.0
ERROR_SCALE = 0.01
EFFORT_WEIGHT = 0.05
MAX_ERROR = 0.05
#: steps of an episode with the default duration and period: Track-v0's registered
#: ``max_episode_steps`` (:mod:`falcon_twin.envs`)
MAX_EPISODE_STEPS = round(DURATION / CONTROL_PERIOD)
_V_MAX = 1.0  # m/s, bound of the reference rate in the observation


def outcome(error, failed, k, a0, a1, a2, max_error, error_scale, effort_weight, worst,
            n_steps):
    """The reward terms and ends of step ``k`` (see the module docstring): ``(reward,
    reward_error, reward_effort, reward_termination, terminated, truncated)``; ``error`` m
    (any value when ``failed``), ``a0, a1, a2`` the clipped action. Plain floats and bools, so
    the compiled path runs this very function through numba
    (:mod:`falcon_twin.envs.track_fast`)."""
    e = math.inf if failed else error
    reward_error = -min(e, max_error) / error_scale
    reward_effort = -effort_weight * (((a0 * a0 + a1 * a1) + a2 * a2) / 3.0)  # mean(a^2)
    terminated = failed or e > max_error
    reward_termination = -worst * (n_steps - k) if terminated else 0.0
    reward = (reward_error + reward_effort) + reward_termination
    return reward, reward_error, reward_effort, reward_termination, terminated, k >= n_steps


@dataclass(frozen=True)
class TrackingSpec:
    """The tracking task of one robot with checked arguments (:func:`tracking_spec`) and what
    follows from them: ``n_steps``, the observation bounds ``obs_low``/``obs_high`` ``(15,)``
    and ``worst``."""

    params: FalconParams
    family: str
    duration: float
    control_period: float
    duty_limit: float
    error_scale: float
    effort_weight: float
    max_error: float
    n_steps: int
    obs_low: np.ndarray
    obs_high: np.ndarray
    worst: float  # the reward of one step at the worst rate (termination charge)

    def episode_family(self, rng: np.random.Generator, family: str | None = None) -> str:
        """The family of an episode: ``family`` (default the task's), or for ``"mixed"`` one of
        :data:`~falcon_twin.envs.references.FAMILIES` drawn from ``rng``."""
        family = self.family if family is None else family
        if family == MIXED:
            family = FAMILIES[int(rng.integers(len(FAMILIES)))]
        if family not in FAMILIES:
            raise ValueError(f"options['family'] must be one of {', '.join(FAMILIES)}, "
                             f"got {family!r}")
        return family

    def draw_reference(self, rng: np.random.Generator, family: str, start):
        """The reference of an episode of ``family`` (not ``"mixed"``), drawn from ``rng``,
        starting at ``start`` (3,) m: a :class:`~falcon_twin.control.trajectory.Trajectory`
        over ``duration``."""
        return make_reference(family, self.params, rng, self.duration, start=start)

    def time(self, k: int) -> float:
        """The time (s) at the end of step ``k``, where the reference is read."""
        return k * self.control_period

    def observation(self, theta1, theta1_dot, platform, x_ref, v_ref) -> np.ndarray:
        """The flat observation ``(15,)`` float64 of its parts (each (3,), SI), clipped into
        the bounds."""
        obs = np.concatenate([theta1, theta1_dot, platform, x_ref, v_ref])
        return np.clip(obs, self.obs_low, self.obs_high)

    def bounds(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` (3,) of the observation part ``key`` of :data:`OBSERVATION_KEYS`."""
        i = 3 * OBSERVATION_KEYS.index(key)
        return self.obs_low[i:i + 3].copy(), self.obs_high[i:i + 3].copy()

    def outcome(self, error: float, failed: bool, k: int, action) -> tuple:
        """:func:`outcome` of step ``k`` with this task's weights; ``action`` (3,) clipped."""
        a0, a1, a2 = (float(v) for v in action)
        return outcome(error, failed, k, a0, a1, a2, self.max_error, self.error_scale,
                       self.effort_weight, self.worst, self.n_steps)


def tracking_spec(params: FalconParams, *, family: str = MIXED, duration: float = DURATION,
                  control_period: float = CONTROL_PERIOD, duty_limit: float = DUTY_LIMIT,
                  error_scale: float = ERROR_SCALE, effort_weight: float = EFFORT_WEIGHT,
                  max_error: float = MAX_ERROR) -> TrackingSpec:
    """:class:`TrackingSpec` of ``params`` and the task's arguments (``ValueError`` on bad
    ones: the argument, its value and what it must be)."""
    if family not in (*FAMILIES, MIXED):
        raise ValueError(f"family must be one of {', '.join((*FAMILIES, MIXED))}, "
                         f"got {family!r}")
    for name, value in (("duration", duration), ("control_period", control_period),
                        ("error_scale", error_scale), ("max_error", max_error)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive and finite, got {value!r}")
    if not 0 < duty_limit <= 1:
        raise ValueError(f"duty_limit must lie in (0, 1], got {duty_limit!r}")
    if not effort_weight >= 0:
        raise ValueError(f"effort_weight must be non-negative, got {effort_weight!r}")
    p = params
    reach = p.a + p.b + 2 * p.d + abs(p.r - p.c)
    w_max = 2.0 * motor.no_load_speed(p)
    lo_th, hi_th = p.theta1_range
    pos_lo, pos_hi = [-reach, -reach, -reach], [reach, reach, 2 * reach]
    low = np.array([lo_th - 0.1] * 3 + [-w_max] * 3 + pos_lo * 2 + [-_V_MAX] * 3)
    high = np.array([hi_th + 0.1] * 3 + [w_max] * 3 + pos_hi * 2 + [_V_MAX] * 3)
    low.setflags(write=False)
    high.setflags(write=False)
    return TrackingSpec(
        params=p, family=family, duration=float(duration),
        control_period=float(control_period), duty_limit=float(duty_limit),
        error_scale=float(error_scale), effort_weight=float(effort_weight),
        max_error=float(max_error), n_steps=int(round(float(duration) / float(control_period))),
        obs_low=low, obs_high=high,
        worst=float(max_error) / float(error_scale) + float(effort_weight))

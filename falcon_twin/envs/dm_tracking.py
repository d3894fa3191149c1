"""The tracking task of ``FalconTwin/Track-v0`` as a ``dm_env`` environment (dm_control).

``load(...)`` returns a :class:`dm_control.rl.control.Environment` over :class:`Physics`, a
:class:`dm_control.mujoco.Physics` of the generated MJCF (:func:`falcon_twin.model.build`: the
same model, with the DC motor law of :mod:`falcon_twin.motor` in its actuators, that
:class:`~falcon_twin.backends.sim.SimBackend` steps), and :class:`TrackingTask`. The physics
steps the plant core (:class:`falcon_twin.plant.Plant`, attached to the physics' own model and
data): the task's PWM duty goes through the board's PWM stage to the actuators, and after
every physics step the plant feeds the motor shaft angles to the encoder model
(:mod:`falcon_twin.encoder`: quadrature by default as in Track-v0, or the single channel with
the latched commanded direction of thesis 5.4; the task writes the duty as is, without the
firmware's direction latch that SimBackend can run in pwm mode); the task
turns the counts into angles (Fig 20, ``encodersToAngles``), estimates the joint velocity from
them as SimBackend does for Track-v0 (the counts differentiated over ``velocity_window``,
:data:`VELOCITY_WINDOW`, unfiltered: :class:`~falcon_twin.control.velocity_loop.
VelocityEstimator` with ``tau = 0``) and the platform position
by forward geometry, and draws the references of :mod:`falcon_twin.envs.references` from its
own random generator (seeded from dm_control's ``random``).

Action spec ``BoundedArray((3,), float64, -1, 1)``: PWM duty of motors 1-3 over ``duty_limit``.

Observations (an ``OrderedDict``; ``flat_observation=True`` concatenates them in this order):

===================  =====  =============================================  ======
key                  shape  what                                           unit
===================  =====  =============================================  ======
``theta1``           (3,)   actuated angles from the encoder counts        rad
``theta1_dot``       (3,)   joint velocities estimated from the counts     rad/s
``platform``         (3,)   platform position by forward geometry          m
``reference``        (3,)   reference position x*                          m
``reference_rate``   (3,)   reference velocity x*_dot                      m/s
===================  =====  =============================================  ======

The task is :mod:`falcon_twin.envs.tracking`'s, the one Track-v0 runs: the same argument
checks and defaults, observation parts and bounds (``BoundedArray`` specs, the observations
clipped into them), the reference drawn the same way and read at ``k control_period``, and the
reward of :func:`~falcon_twin.envs.tracking.outcome`: ``-min(e, max_error) / error_scale -
effort_weight * mean(a^2)`` with ``e`` the true distance to the reference, and on a terminating
step the remaining steps at the worst rate (:meth:`TrackingTask.reward_terms` gives the
terms). An episode ends with discount 0 when it terminates (``e > max_error``, or a
non-finite position) and with discount 1 when it is truncated after ``duration`` s
(``n_steps`` steps; a terminating last step has discount 0).
"""

from __future__ import annotations

import collections
import math

import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.mujoco import wrapper
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from falcon_twin import model
from falcon_twin.control.controller import PlatformEstimator
from falcon_twin.control.velocity_loop import VelocityEstimator, counts_to_angle
from falcon_twin.envs import tracking
from falcon_twin.envs.base import resolve_robot
from falcon_twin.envs.tracking import tracking_spec
from falcon_twin.model import names
from falcon_twin.params import FalconParams
from falcon_twin.plant import Plant

__all__ = ["Physics", "TrackingTask", "load", "VELOCITY_WINDOW"]

#: s, the count history of the joint-velocity observation: SimBackend's default
#: ``velocity_window``, what Track-v0 observes (tests/test_envs_dm.py steps both side by side)
VELOCITY_WINDOW = 0.01

class Physics(dm_mujoco.Physics):
    """dm_control physics of the generated Falcon model, with named accessors; stepping, the
    PWM stage and the encoders are the plant core's (:class:`falcon_twin.plant.Plant`,
    attached to this physics' own model and data), as in SimBackend."""

    params: FalconParams | None = None
    plant: Plant | None = None

    @classmethod
    def from_params(cls, params: FalconParams, encoder: str = "quadrature",
                    **build_kwargs) -> Physics:
        """Physics of ``model.build(params, **build_kwargs)`` (an MjSpec, compiled), driven
        by a :class:`~falcon_twin.plant.Plant` with an encoder model of
        :mod:`falcon_twin.encoder` (``"quadrature"`` or ``"single"``)."""
        mj = model.build(params, **build_kwargs).compile()
        physics = cls.from_model(wrapper.MjModel(mj))
        physics.params = params
        physics.plant = Plant(params, encoder=encoder, model=physics.model.ptr,
                              data=physics.data.ptr)
        return physics

    @property
    def encoder(self):
        """The plant's encoder model."""
        return self.plant.encoder

    @property
    def home_theta1(self) -> np.ndarray:
        return self.plant.home_theta1

    def reset_to_home(self) -> None:
        """The keyframe built from the analytic IGM (the assembled home pose); the encoders
        are zeroed there (homing)."""
        with self.reset_context():
            self.plant.home()

    def set_control(self, control) -> None:
        """The duty (3,) in [-1, 1], through the board's PWM stage
        (:meth:`falcon_twin.plant.Plant.write`)."""
        self.plant.write(control)

    def step(self, nstep: int = 1) -> None:
        """``nstep`` physics steps of the plant with the duty held, the encoders fed after
        each; a blown-up state raises dm_control's ``PhysicsError``."""
        with self.check_invalid_state():
            self.plant.step(nstep, check=False)

    def counts(self) -> np.ndarray:
        """Encoder counts since homing, int (3,)."""
        return self.plant.counts

    def motor_angles(self) -> np.ndarray:
        """True theta1 of legs 1-3, rad."""
        return self.named.data.qpos[list(names.MOTOR_JOINTS)].copy()

    def platform_position(self) -> np.ndarray:
        """True platform point p, m, base frame (the platform's free joint)."""
        return self.named.data.qpos[names.PLATFORM_JOINT][:3].copy()


class TrackingTask(base.Task):
    """The tracking task of :mod:`falcon_twin.envs.tracking` as a dm_control task; see the
    module docstring. ``task`` is its :class:`~falcon_twin.envs.tracking.TrackingSpec`."""

    def __init__(
        self,
        params: FalconParams,
        *,
        family: str = tracking.MIXED,
        duration: float = tracking.DURATION,
        control_period: float = tracking.CONTROL_PERIOD,
        duty_limit: float = tracking.DUTY_LIMIT,
        error_scale: float = tracking.ERROR_SCALE,
        effort_weight: float = tracking.EFFORT_WEIGHT,
        max_error: float = tracking.MAX_ERROR,
        velocity_window: float = VELOCITY_WINDOW,
        random=None,
    ) -> None:
        self.task = task = tracking_spec(
            params, family=family, duration=duration, control_period=control_period,
            duty_limit=duty_limit, error_scale=error_scale, effort_weight=effort_weight,
            max_error=max_error)
        if not velocity_window >= task.control_period:
            raise ValueError(f"velocity_window must be at least one control period "
                             f"({task.control_period} s), got {velocity_window!r}")
        self.velocity_window = float(velocity_window)
        super().__init__(random=random)
        self.params = params
        self.family = task.family
        self.duration = task.duration
        self.control_period = task.control_period
        self.duty_limit = task.duty_limit
        self.error_scale = task.error_scale
        self.effort_weight = task.effort_weight
        self.max_error = task.max_error
        self.n_steps = task.n_steps
        self.reference = None
        self._action = np.zeros(3)

    # -- episode ------------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        physics.reset_to_home()
        rng = np.random.default_rng(self.random.randint(2**31 - 1))
        family = self.task.episode_family(rng)
        self.episode_family = family
        self._theta0 = physics.home_theta1
        # the counts differentiated over velocity_window, unfiltered: SimBackend's estimate
        window = max(1, int(round(self.velocity_window / self.control_period)))
        self._velocity = VelocityEstimator(self.params, self.control_period, window=window,
                                           tau=0.0)
        self._action = np.zeros(3)
        self._k = 0
        self._outcome = None
        self._read_encoders(physics)
        self._platform = PlatformEstimator(self.params)
        self._xyz = self._platform.update(self._theta)
        self.reference = self.task.draw_reference(rng, family, self._xyz)
        self._ref = self.reference(0.0)
        self._error = self._true_error(physics)

    def before_step(self, action, physics: Physics) -> None:
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        self._action = a
        physics.set_control(a * self.duty_limit)

    def after_step(self, physics: Physics) -> None:
        self._k += 1
        self._read_encoders(physics)
        self._xyz = self._platform.update(self._theta)
        self._ref = self.reference(self.task.time(self._k))
        self._error = self._true_error(physics)
        self._outcome = self.task.outcome(self._error, not math.isfinite(self._error), self._k,
                                          self._action)

    def _read_encoders(self, physics: Physics) -> None:
        counts = physics.counts()
        self._theta = counts_to_angle(self.params, counts, self._theta0)  # Fig 20
        self._theta_dot = self._velocity.update(counts)

    def _true_error(self, physics: Physics) -> float:
        e = float(np.linalg.norm(physics.platform_position() - self._ref[0]))
        return e if math.isfinite(e) else math.inf

    # -- specs and signals --------------------------------------------------------------
    def action_spec(self, physics: Physics):
        return specs.BoundedArray((3,), np.float64, -np.ones(3), np.ones(3), name="duty")

    def observation_spec(self, physics: Physics):
        return collections.OrderedDict(
            (key, specs.BoundedArray((3,), np.float64, *self.task.bounds(key), name=key))
            for key in tracking.OBSERVATION_KEYS
        )

    def get_observation(self, physics: Physics):
        flat = self.task.observation(self._theta, self._theta_dot, self._xyz, *self._ref)
        return collections.OrderedDict(
            (key, flat[3 * i:3 * i + 3].copy())
            for i, key in enumerate(tracking.OBSERVATION_KEYS))

    def error(self, physics: Physics) -> float:
        """True distance (m) between the platform and the reference after the last step
        (``inf`` when the position is not finite)."""
        return self._error

    def reward_terms(self) -> dict:
        """The terms of the last step's reward (:func:`falcon_twin.envs.tracking.outcome`):
        ``reward_error``, ``reward_effort``, ``reward_termination``."""
        if self._outcome is None:
            raise RuntimeError("no step since the reset")
        return dict(zip(("reward_error", "reward_effort", "reward_termination"),
                        self._outcome[1:4], strict=True))

    def get_reward(self, physics: Physics) -> float:
        return float(self._outcome[0])

    def get_termination(self, physics: Physics):
        _, _, _, _, terminated, truncated = self._outcome
        if terminated:
            return 0.0  # discount 0: the episode failed
        if truncated:
            return 1.0  # the task's time limit: discount 1
        return None


def load(
    preset: str = "original",
    params_file: str | None = None,
    *,
    duration: float = tracking.DURATION,
    control_period: float = tracking.CONTROL_PERIOD,
    random=None,
    encoder: str = "quadrature",
    environment_kwargs: dict | None = None,
    params: FalconParams | None = None,
    **task_kwargs,
) -> control.Environment:
    """The tracking task of ``preset`` (or the parameter file ``params_file``) as a
    :class:`dm_control.rl.control.Environment`; ``random`` seeds the task (an int or a
    ``numpy.random.RandomState``), ``task_kwargs`` go to :class:`TrackingTask`. The task ends
    its episodes itself (:meth:`TrackingTask.get_termination`), so the environment has no
    ``time_limit`` of its own."""
    p = resolve_robot(preset, params_file, params)
    physics = Physics.from_params(p, encoder=encoder)
    steps = control_period / physics.timestep()
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise ValueError(f"control_period {control_period} s must be a whole number of physics "
                         f"steps of {physics.timestep()} s")
    task = TrackingTask(p, duration=duration, control_period=control_period, random=random,
                        **task_kwargs)
    return control.Environment(physics, task, control_timestep=control_period,
                               **(environment_kwargs or {}))

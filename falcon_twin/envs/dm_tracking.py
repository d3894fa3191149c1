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
them (:class:`~falcon_twin.control.velocity_loop.VelocityEstimator`) and the platform position
by forward geometry, and draws the references of :mod:`falcon_twin.envs.references` from its
own random generator.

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

Reward and termination as in Track-v0: ``-min(e, max_error) / error_scale -
effort_weight * mean(a^2)`` with ``e`` the true distance to the reference; an episode ends with
discount 0 when ``e > max_error`` and after ``duration`` s (time limit, discount 1).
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
from falcon_twin.envs.base import resolve_robot
from falcon_twin.envs.references import FAMILIES, make_reference
from falcon_twin.model import names
from falcon_twin.params import FalconParams
from falcon_twin.plant import Plant

__all__ = ["Physics", "TrackingTask", "load"]

_MIXED = "mixed"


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
    """Track a reference with motor duties; see the module docstring."""

    def __init__(
        self,
        params: FalconParams,
        *,
        family: str = _MIXED,
        duration: float = 2.0,
        control_period: float = 0.005,
        duty_limit: float = 1.0,
        error_scale: float = 0.01,
        effort_weight: float = 0.05,
        max_error: float = 0.05,
        random=None,
    ) -> None:
        if family not in (*FAMILIES, _MIXED):
            raise ValueError(f"family must be one of {', '.join((*FAMILIES, _MIXED))}, "
                             f"got {family!r}")
        if not 0 < duty_limit <= 1:
            raise ValueError(f"duty_limit must lie in (0, 1], got {duty_limit!r}")
        super().__init__(random=random)
        self.params = params
        self.family = family
        self.duration = float(duration)
        self.control_period = float(control_period)
        self.duty_limit = float(duty_limit)
        self.error_scale = float(error_scale)
        self.effort_weight = float(effort_weight)
        self.max_error = float(max_error)
        self.reference = None
        self._action = np.zeros(3)

    # -- episode ------------------------------------------------------------------------
    def initialize_episode(self, physics: Physics) -> None:
        physics.reset_to_home()
        rng = np.random.default_rng(self.random.randint(2**31 - 1))
        family = self.family
        if family == _MIXED:
            family = FAMILIES[int(rng.integers(len(FAMILIES)))]
        self.episode_family = family
        self._theta0 = physics.home_theta1
        self._t0 = float(physics.data.time)
        self._velocity = VelocityEstimator(self.params, self.control_period)
        self._action = np.zeros(3)
        self._read_encoders(physics)
        self._platform = PlatformEstimator(self.params)
        start = self._platform.update(self._theta)
        self.reference = make_reference(family, self.params, rng, self.duration, start=start)

    def before_step(self, action, physics: Physics) -> None:
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        self._action = a
        physics.set_control(a * self.duty_limit)

    def after_step(self, physics: Physics) -> None:
        self._read_encoders(physics)

    def _read_encoders(self, physics: Physics) -> None:
        counts = physics.counts()
        self._theta = counts_to_angle(self.params, counts, self._theta0)  # Fig 20
        self._theta_dot = self._velocity.update(counts)

    # -- specs and signals --------------------------------------------------------------
    def action_spec(self, physics: Physics):
        return specs.BoundedArray((3,), np.float64, -np.ones(3), np.ones(3), name="duty")

    def observation_spec(self, physics: Physics):
        return collections.OrderedDict(
            (key, specs.Array((3,), np.float64, name=key))
            for key in ("theta1", "theta1_dot", "platform", "reference", "reference_rate")
        )

    def _time(self, physics: Physics) -> float:
        return float(physics.data.time) - self._t0

    def get_observation(self, physics: Physics):
        x_ref, v_ref = self.reference(self._time(physics))
        obs = collections.OrderedDict()
        obs["theta1"] = self._theta.copy()
        obs["theta1_dot"] = self._theta_dot.copy()
        obs["platform"] = self._platform.update(self._theta)
        obs["reference"] = x_ref
        obs["reference_rate"] = v_ref
        return obs

    def error(self, physics: Physics) -> float:
        """True distance (m) between the platform and the reference."""
        x_ref, _ = self.reference(self._time(physics))
        e = float(np.linalg.norm(physics.platform_position() - x_ref))
        return e if math.isfinite(e) else math.inf

    def get_reward(self, physics: Physics) -> float:
        e = self.error(physics)
        return (-min(e, self.max_error) / self.error_scale
                - self.effort_weight * float(np.mean(self._action**2)))

    def get_termination(self, physics: Physics):
        if self.error(physics) > self.max_error:
            return 0.0  # discount 0: the episode failed
        return None


def load(
    preset: str = "original",
    params_file: str | None = None,
    *,
    duration: float = 2.0,
    control_period: float = 0.005,
    random=None,
    encoder: str = "quadrature",
    environment_kwargs: dict | None = None,
    params: FalconParams | None = None,
    **task_kwargs,
) -> control.Environment:
    """The tracking task of ``preset`` (or the parameter file ``params_file``) as a
    :class:`dm_control.rl.control.Environment`; ``random`` seeds the task (an int or a
    ``numpy.random.RandomState``), ``task_kwargs`` go to :class:`TrackingTask`."""
    p = resolve_robot(preset, params_file, params)
    physics = Physics.from_params(p, encoder=encoder)
    steps = control_period / physics.timestep()
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise ValueError(f"control_period {control_period} s must be a whole number of physics "
                         f"steps of {physics.timestep()} s")
    task = TrackingTask(p, duration=duration, control_period=control_period, random=random,
                        **task_kwargs)
    return control.Environment(physics, task, time_limit=duration,
                               control_timestep=control_period,
                               **(environment_kwargs or {}))

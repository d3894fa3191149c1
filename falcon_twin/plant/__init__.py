"""The simulated robot below the Backend interface, in one place.

- :class:`Plant` (:mod:`falcon_twin.plant.core`): the compiled model, the DC motor and the
  board's PWM stage, the encoders, external forces, ground truth, set_pose and divergence
  detection; stepped by a compiled kernel (:mod:`falcon_twin.plant.fast`) tested against its
  plain Python reference.
- :class:`BoardVelocityLoop` (:mod:`falcon_twin.plant.board`): the board's velocity loop as
  the firmware runs it.

:class:`~falcon_twin.backends.sim.SimBackend`, the dm_env physics
(:mod:`falcon_twin.envs.dm_tracking`), the co-simulation's plant
(:class:`~falcon_twin.backends.hil.CoSimulation`) and the dynamics validation all step a
:class:`Plant`.
"""

from falcon_twin.plant.board import DEFAULT_GAINS, BoardGains, BoardVelocityLoop, pwm_duty
from falcon_twin.plant.core import PWM_MODES, DivergenceError, Plant, Sample, duty_to_pwm

__all__ = ["Plant", "Sample", "DivergenceError", "PWM_MODES", "duty_to_pwm", "pwm_duty",
           "BoardVelocityLoop", "BoardGains", "DEFAULT_GAINS"]

"""The hand-tuned gains of the Cartesian PID force controller (thesis 6.1-6.2, Fig 18), the one
set every user takes: :class:`~falcon_twin.control.haptic.HapticController`'s defaults, the
ellipse experiment's cases (:mod:`falcon_twin.experiments.ellipse`), the start of the gain
tuning (:func:`falcon_twin.envs.gains.hand_tuned`) and GainTuning-v0's force limit.

Where they came from: the thesis gives no values ("determined experimentally", 6.1). The
ellipse experiment chose ``K_p = 200`` N/m as a stiffness a Falcon renders comfortably, then
``K_d = 20`` N s/m and ``K_i = 2000`` N/(m s) for the D and I terms that 6.2 proposes against
the lag and the steady-state error of Fig 19; with all three the PID cases follow the Fig 19
ellipse to about 0.1 mm RMSE per axis on the simulator with quadrature encoders (the ellipse
table of the docs' Control page).
``FORCE_LIMIT`` is about the Falcon's peak force.

    F = K_p (x* - x) + K_i int (x* - x) dt + K_d (x*_dot - x_dot)       (Fig 18, 6.2)
"""

from __future__ import annotations

from types import MappingProxyType

__all__ = ["HAND_TUNED", "FORCE_LIMIT"]

#: the hand-tuned Cartesian gains, SI: ``kp`` N/m, ``kd`` N s/m, ``ki`` N/(m s) (read-only;
#: ``dict(HAND_TUNED)`` for a copy)
HAND_TUNED = MappingProxyType({"kp": 200.0, "kd": 20.0, "ki": 2000.0})
#: N, bound on the norm of the commanded force: about the Falcon's peak force
FORCE_LIMIT = 10.0

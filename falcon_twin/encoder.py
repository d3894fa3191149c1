"""Optical encoders on the three motor shafts, as the controller sees them (thesis 5.4).

Two kinds, both vectorised over the motors and fed the true motor-shaft angle (rad, relative
to the angle at homing) after every physics step:

- :class:`QuadratureEncoder`: two channels in quadrature, an ideal up/down counter: the count
  is the motor angle quantised to ``2 pi / counts_per_turn`` (the Falcon's own board,
  1280 counts per motor turn, NOTES).
- :class:`SingleChannelEncoder`: the thesis prototype (5.4, 5.5): one channel, a count on every
  rising edge, the sign taken from the direction the firmware last commanded. The wheel reads
  high on the first half of each slot pitch ``[k D, k D + D/2)``, so rising edges lie at
  ``k D`` when turning forward and at ``k D + D/2`` when turning backward. A motor that keeps
  coasting after the command changes sign would be counted the wrong way, so the new direction
  is latched only once no edge has arrived for ``rest_time`` seconds (NOTES).

``counts`` are integers; ``counts / counts_per_radian`` is the joint angle change since homing
(:attr:`falcon_twin.params.FalconParams.counts_per_radian`).
"""

from __future__ import annotations

import abc

import numpy as np

__all__ = [
    "Encoder", "QuadratureEncoder", "SingleChannelEncoder", "DirectionLatch", "make_encoder",
]


class Encoder(abc.ABC):
    """Common state: counts ``(n,)`` int64, slot pitch ``pitch`` (rad of motor shaft)."""

    def __init__(self, counts_per_turn: int, n: int = 3) -> None:
        if not (isinstance(counts_per_turn, int | np.integer) and counts_per_turn > 0):
            raise ValueError(f"counts_per_turn must be a positive integer, got {counts_per_turn!r}")
        self.counts_per_turn = int(counts_per_turn)
        self.pitch = 2.0 * np.pi / self.counts_per_turn
        self.n = n
        self.counts = np.zeros(n, dtype=np.int64)
        self._angle = np.zeros(n)

    def reset(self, time: float = 0.0) -> None:
        """Zero the counts at the current pose (homing); later angles are relative to it."""
        self.counts[:] = 0
        self._angle[:] = 0.0

    def set(self, motor_angle, time: float = 0.0) -> np.ndarray:
        """Jump to ``motor_angle`` (n,) rad since reset, as if counted without error (used when
        a simulator teleports the robot); returns the counts."""
        angle = np.asarray(motor_angle, dtype=float)
        self._angle = angle.copy()
        self.counts[:] = np.floor(angle / self.pitch + 0.5).astype(np.int64)
        return self.counts.copy()

    @abc.abstractmethod
    def update(self, motor_angle, commanded_sign, time: float) -> np.ndarray:
        """Feed the true motor angles ``(n,)`` (rad since reset) and the sign of the command
        in force ``(n,)``; returns the counts ``(n,)``."""


class QuadratureEncoder(Encoder):
    """Ideal quadrature decoding: the count follows the shaft both ways (home at the centre
    of a count, so the quantisation error is within +-pitch/2)."""

    def update(self, motor_angle, commanded_sign=None, time: float = 0.0) -> np.ndarray:
        angle = np.asarray(motor_angle, dtype=float)
        self._angle = angle.copy()
        self.counts[:] = np.floor(angle / self.pitch + 0.5).astype(np.int64)
        return self.counts.copy()


class SingleChannelEncoder(Encoder):
    """One channel, rising edges counted with the latched commanded direction (thesis 5.4).

    ``rest_time``: seconds without an edge after which the motor counts as at rest and a
    changed command sign is adopted as the new counting direction (NOTES). ``phase`` places
    the home angle inside the slot pattern, as a fraction of the pitch.
    """

    def __init__(self, counts_per_turn: int, n: int = 3, *, rest_time: float = 0.02,
                 phase: float = 0.25) -> None:
        super().__init__(counts_per_turn, n)
        if not rest_time >= 0:
            raise ValueError(f"rest_time must be non-negative, got {rest_time!r}")
        if not 0.0 <= phase < 1.0:
            raise ValueError(f"phase must be in [0, 1), got {phase!r}")
        self.rest_time = float(rest_time)
        self.phase = float(phase)
        self.direction = np.ones(n, dtype=np.int64)
        self._last_edge = np.zeros(n)

    def reset(self, time: float = 0.0) -> None:
        super().reset(time)
        self.direction[:] = 1
        self._last_edge[:] = time

    def update(self, motor_angle, commanded_sign, time: float) -> np.ndarray:
        new = np.asarray(motor_angle, dtype=float)
        sign = np.sign(np.asarray(commanded_sign, dtype=float)).astype(np.int64)
        at_rest = time - self._last_edge >= self.rest_time
        adopt = (sign != 0) & (sign != self.direction) & at_rest
        self.direction[adopt] = sign[adopt]
        a = self._angle * (1.0 / self.pitch) + self.phase  # position in slot pitches
        b = new * (1.0 / self.pitch) + self.phase
        fwd = np.floor(b) - np.floor(a)  # rising edges at k D, turning forward
        bwd = np.floor(a - 0.5) - np.floor(b - 0.5)  # rising edges at k D + D/2, backward
        edges = np.where(b > a, fwd, bwd).astype(np.int64)  # both 0 when b == a
        self.counts += self.direction * edges
        self._last_edge[edges > 0] = time
        self._angle = new.copy()
        return self.counts.copy()


class DirectionLatch:
    """The firmware's direction latch (``enc::DirectionLatch`` of ``firmware/core/encoder.h``),
    vectorised over the motors: a command that reverses a moving (or just driven) motor is held
    at zero output until no count has changed for ``rest_time`` and the output has been zero
    for ``rest_time``; only then does the counting direction follow the command. So a
    single-channel encoder never counts a coasting motor the wrong way (NOTES)."""

    def __init__(self, n: int = 3, rest_time: float = 0.030) -> None:
        if not rest_time >= 0:
            raise ValueError(f"rest_time must be non-negative, got {rest_time!r}")
        self.n = n
        self.rest_time = float(rest_time)
        self.dir = np.ones(n, dtype=np.int64)
        self.holding = np.zeros(n, dtype=bool)
        self.reset(np.zeros(n, dtype=np.int64), 0.0)

    def reset(self, counts, now: float) -> None:
        """Counts at rest now (homing): keeps the direction, clears the timers."""
        self._last_counts = np.array(counts, dtype=np.int64)
        self._last_move = np.full(self.n, float(now))
        self._zero_since = np.full(self.n, float(now))
        self._out_zero = np.ones(self.n, dtype=bool)
        self.holding[:] = False

    def apply(self, wanted, counts, now: float) -> np.ndarray:
        """The output (n,) to apply this tick: ``wanted``, or 0 where a reversal waits."""
        wanted = np.asarray(wanted, dtype=float)
        counts = np.asarray(counts, dtype=np.int64)
        moved = counts != self._last_counts
        self._last_counts = counts.copy()
        self._last_move[moved] = now
        want_dir = np.sign(wanted).astype(np.int64)
        reverse = (want_dir != 0) & (want_dir != self.dir)
        rest = (self._out_zero & (now - self._last_move >= self.rest_time)
                & (now - self._zero_since >= self.rest_time))
        adopt = reverse & rest
        self.dir[adopt] = want_dir[adopt]
        self.holding = reverse & ~rest
        out = np.where(self.holding, 0.0, wanted)
        became_zero = (out == 0) & ~self._out_zero
        self._zero_since[became_zero] = now
        self._out_zero = out == 0
        return out


def make_encoder(kind: str, counts_per_turn: int, n: int = 3, **kwargs) -> Encoder:
    """``"quadrature"`` or ``"single"`` (single channel, thesis 5.4)."""
    if kind == "quadrature":
        return QuadratureEncoder(counts_per_turn, n)
    if kind == "single":
        return SingleChannelEncoder(counts_per_turn, n, **kwargs)
    raise ValueError(f"encoder must be 'quadrature' or 'single', got {kind!r}")

"""Excitation runs for system identification: open-loop PWM episodes from a known rest pose.

The prototype's encoders have one channel (thesis 5.4): the firmware counts every edge in the
direction it latched from the commanded sign, and lets a command reverse a motor only at rest
(``firmware/core/encoder.h``). Gravity moves the legs without a command, so a leg lowered by
gravity under a lifting command is counted upward: with this firmware the counts do not give
the position of a gravity-loaded leg. What they do give, while every command is >= 0, is the
*total variation* of each motor angle, ``theta_meas(t) = theta_meas(t_e) + integral
|theta1_dot| dt`` (:func:`falcon_twin.twin.sysid.measured_angles`): a known sensor.

So the excitation is a train of open-loop episodes, each from a known pose, the robot at rest
on its lower crank stops (where gravity lays it with the motors off):

1. ``lift``: non-negative duties, a common multi-sine (the platform moves along the axis) plus
   a smaller one per leg, around ``base``; the counting direction is +1 throughout;
2. ``drop``: zero duty, the legs fall back (braked by the back-EMF);
3. ``reset``: ``-reset_duty`` on every leg (a reversal, accepted once the leg is at rest),
   which brings a leg that stayed up down onto its stop;
4. ``settle``: zero duty, at rest on the stops again.

``meta["episodes"]`` lists ``[start, end]`` (s, log time) of the lift and drop phases: the
stretches :mod:`falcon_twin.twin.sysid` fits. No feedback is used: every backend (simulator,
co-simulation, prototype) runs the same command sequence.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from falcon_twin.backends.base import Backend, Command
from falcon_twin.logs import RunLogWriter

__all__ = ["episode_duties", "run_excitation"]

_FREQS = np.array([1.0, 2.3, 4.1])  # Hz
_WEIGHTS = np.array([1.0, 0.6, 0.4])


def episode_duties(n: int, dt: float, rng: np.random.Generator, *, base: float,
                   amplitude: float, own: float) -> np.ndarray:
    """Lift-phase duties ``(n, 3)`` (>= 0): ``base + amplitude (common + own * per-leg)``
    multi-sines of unit peak weight sum 2."""
    t = np.arange(n)[:, None] * dt
    common = (np.sin(2 * np.pi * _FREQS * t + rng.uniform(0, 2 * np.pi, 3)) * _WEIGHTS).sum(1)
    legs = np.stack([(np.sin(2 * np.pi * 1.3 * _FREQS * t + rng.uniform(0, 2 * np.pi, 3))
                      * _WEIGHTS).sum(1) for _ in range(3)], axis=1)
    return np.clip(base + amplitude * 0.5 * (common[:, None] + own * legs), 0.0, 1.0)


def run_excitation(robot: Backend, path, *, episodes: int = 10, seed: int = 1,
                   base: float = 0.068, amplitude: float = 0.035, own: float = 0.3,
                   lift: float = 0.45, drop: float = 0.5, reset: float = 0.35,
                   reset_duty: float = 0.15, settle: float = 0.25, **meta) -> Path:
    """Homes ``robot`` (an open backend, PWM commands), runs ``episodes`` episodes (see the module
    docstring) and writes the run log to ``path``; returns the path."""
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes!r}")
    for name, value in (("lift", lift), ("drop", drop), ("reset", reset), ("settle", settle)):
        if not value > 0:
            raise ValueError(f"{name} must be a positive duration in s, got {value!r}")
    rng = np.random.default_rng(seed)
    backend = robot
    dt = backend.control_period
    steps = {k: max(1, int(round(v / dt))) for k, v in
             (("lift", lift), ("drop", drop), ("reset", reset), ("settle", settle))}
    backend.home()
    spans: list[list[float]] = []
    settings = dict(episodes=episodes, seed=seed, base=base, amplitude=amplitude, own=own,
                    lift=lift, drop=drop, reset=reset, reset_duty=reset_duty, settle=settle)
    with RunLogWriter(path, backend.params, backend=meta.pop("backend", type(backend).__name__),
                      experiment="sysid-excitation", excitation=settings, **meta) as log:

        def run(duties) -> float:
            state = None
            for u in duties:
                backend.write(Command.pwm(u))
                state = backend.step()
                log.record(state)
            return state.time

        t = run(np.zeros((steps["reset"] + steps["settle"], 3)))  # at rest on the stops
        for _ in range(episodes):
            lift_u = episode_duties(steps["lift"], dt, rng, base=base, amplitude=amplitude,
                                    own=own)
            start = t
            run(lift_u)
            t = run(np.zeros((steps["drop"], 3)))
            spans.append([start, t])
            run(np.full((steps["reset"], 3), -abs(reset_duty)))
            t = run(np.zeros((steps["settle"], 3)))
    _set_meta(path, episodes=spans, excitation_start=spans[0][0])
    return Path(path)


def _set_meta(path, **items) -> None:
    """Adds keys to a finished log's metadata line (rewrites line 2)."""
    import json

    path = Path(path)
    head, meta_line, rest = path.read_text(encoding="utf-8").split("\n", 2)
    meta = json.loads(meta_line[len("# meta: "):])
    meta.update(items)
    path.write_text("\n".join([head, "# meta: " + json.dumps(meta), rest]), encoding="utf-8")

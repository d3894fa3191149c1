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
   ``own`` times one per leg (default 0: the same duty on every leg), around ``base``; the
   counting direction is +1 throughout. The default (``base`` 0.085, 0.35 s, 16 episodes)
   reaches joint speeds near 10 rad/s, where the viscous damping shows most, without running
   into the upper crank stops;
2. ``drop``: zero duty, the legs fall back (braked by the back-EMF);
3. ``reset``: ``-reset_duty`` on every leg (a reversal, accepted once the leg is at rest),
   which brings a leg that stayed up down onto its stop;
4. ``settle``: zero duty, at rest on the stops again.

``meta["episodes"]`` lists ``[start, end]`` (s, log time) of the lift and drop phases: the
stretches :mod:`falcon_twin.twin.sysid` fits. No feedback is used: every backend (simulator,
co-simulation, prototype) runs the same command sequence.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from falcon_twin.backends.base import Backend
from falcon_twin.control.controller import OpenLoop, run
from falcon_twin.logs import RunLogWriter

__all__ = ["episode_duties", "step_duties", "run_excitation"]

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


def step_duties(n: int, dt: float, rng: np.random.Generator, *, base: float,
                amplitude: float, own: float, segments: int = 3) -> np.ndarray:
    """Lift-phase duties ``(n, 3)`` (>= 0): ``segments`` constant levels, each a common level
    drawn in ``base +- amplitude`` plus ``own * amplitude`` times a per-leg one in [-1, 1].
    Every switch is a step (the first one from rest): onset, acceleration and the approach
    to each speed separate the delay, the rotor inertia and the damping."""
    if segments < 1:
        raise ValueError(f"segments must be at least 1, got {segments!r}")
    edges = np.linspace(0, n, segments + 1).round().astype(int)
    common = base + amplitude * rng.uniform(-1.0, 1.0, segments)
    legs = own * amplitude * rng.uniform(-1.0, 1.0, (segments, 3))
    levels = common[:, None] + legs
    seg = np.searchsorted(edges[1:], np.arange(n), side="right")
    return np.clip(levels[seg], 0.0, 1.0)


def run_excitation(robot: Backend, path, *, episodes: int = 16, seed: int = 1,
                   base: float = 0.085, amplitude: float = 0.035, own: float = 0.0,
                   lift: float = 0.35, drop: float = 0.5, reset: float = 0.35,
                   reset_duty: float = 0.15, settle: float = 0.25, shape: str = "multisine",
                   segments: int = 3, fit_tail: float | None = None, progress: bool = False,
                   **meta) -> Path:
    """Homes ``robot`` (an open backend, PWM commands), runs ``episodes`` episodes (see the module
    docstring) and writes the run log to ``path``; returns the path. ``shape`` is the lift's
    duty: ``"multisine"`` (:func:`episode_duties`) or ``"steps"`` (:func:`step_duties`,
    ``segments`` levels). ``fit_tail`` (s): the fitted span ends this long into the drop (None:
    the whole drop; the fall onto the stops is sensitive to the pose it starts from).
    ``progress``: a tqdm bar of the control periods on stderr."""
    if shape not in ("multisine", "steps"):
        raise ValueError(f"shape must be 'multisine' or 'steps', got {shape!r}")
    if fit_tail is not None and not 0 < fit_tail <= drop:
        raise ValueError(f"fit_tail must be in (0, drop] s, got {fit_tail!r}")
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
    # the whole command table, phase by phase; ends[i]: the period at which phase i is over
    phases = [np.zeros((steps["reset"] + steps["settle"], 3))]  # at rest on the stops
    for _ in range(episodes):
        if shape == "steps":
            lift_u = step_duties(steps["lift"], dt, rng, base=base, amplitude=amplitude,
                                 own=own, segments=segments)
        else:
            lift_u = episode_duties(steps["lift"], dt, rng, base=base, amplitude=amplitude,
                                    own=own)
        phases += [lift_u, np.zeros((steps["drop"], 3)),
                   np.full((steps["reset"], 3), -abs(reset_duty)), np.zeros((steps["settle"], 3))]
    ends = np.cumsum([len(u) for u in phases])
    # one more (zero) period: the state after the last command is logged too
    duties = np.concatenate(phases + [np.zeros((1, 3))])
    settings = dict(episodes=episodes, seed=seed, base=base, amplitude=amplitude, own=own,
                    lift=lift, drop=drop, reset=reset, reset_duty=reset_duty, settle=settle,
                    shape=shape, segments=segments, fit_tail=fit_tail)
    with RunLogWriter(path, backend.params, backend=meta.pop("backend", type(backend).__name__),
                      experiment="sysid-excitation", excitation=settings, **meta) as log:
        rec = run(backend, OpenLoop(backend.params, dt, duties), len(duties) * dt, log=log,
                  progress="excite" if progress else False)
    t = rec["time"]
    spans = []  # the lift and drop of each episode, [start, end] s
    for e in range(episodes):
        start, t_lift, t_drop = (t[ends[4 * e + k]] for k in range(3))
        spans.append([float(start), float(t_drop if fit_tail is None else t_lift + fit_tail)])
    _set_meta(path, episodes=spans, excitation_start=spans[0][0])
    return Path(path)


def _set_meta(path, **items) -> None:
    """Adds keys to a finished log's metadata line (rewrites line 2)."""
    path = Path(path)
    head, meta_line, rest = path.read_text(encoding="utf-8").split("\n", 2)
    meta = json.loads(meta_line[len("# meta: "):])
    meta.update(items)
    path.write_text("\n".join([head, "# meta: " + json.dumps(meta), rest]), encoding="utf-8")

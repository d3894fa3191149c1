"""``FalconTwin/GainTuning-v0``: choose the gains of the Cartesian PID force controller, one
trajectory segment per step.

An action is a set of gains of :class:`~falcon_twin.control.haptic.HapticController`
(thesis Fig 18 with the D and I terms of 6.2), normalised in a log-scaled box
(:mod:`falcon_twin.envs.gains`). One step homes the simulated robot
(:class:`~falcon_twin.backends.sim.SimBackend`), draws a reference segment from
:mod:`falcon_twin.envs.references` with the env's ``np_random``, runs the controller along it
with the safety layer and workspace fixture of the ellipse experiment, and returns the
tracking-error summary. An episode is ``segments`` steps.

Action space ``Box(-1, 1, (3,), float32)``, ``g = exp(log lo + (a + 1)/2 (log hi - log lo))``:

=====  ==============================  ========  =========================  ========
index  gain                            range     box ``[lo, hi]``           unit
=====  ==============================  ========  =========================  ========
0      K_p, proportional               [-1, 1]   [20, 20000]                N/m
1      K_i, integral                   [-1, 1]   [10, 100000]               N/(m s)
2      K_d, derivative                 [-1, 1]   [0.2, 200]                 N s/m
=====  ==============================  ========  =========================  ========

Observation space ``Box((7,), float32)``, the summary of the last segment (zeros after reset):

=====  =============================================================  ===========  ====
index  observation                                                    range        unit
=====  =============================================================  ===========  ====
0-2    RMSE of the true platform position per axis x, y, z            [0, 1000]    mm
3      largest distance from the reference                           [0, 1000]    mm
4      distance from the reference at the end of the segment         [0, 1000]    mm
5      fraction of periods with the force or a duty saturated        [0, 1]       1
6      unstable: 1 if the run blew up, e-stopped or left             {0, 1}       1
       ``max_error`` from the reference
=====  =============================================================  ===========  ====

Reward: ``-(RMSE + saturation_weight * saturation + instability_penalty * unstable)`` with RMSE
the root mean square of the distance to the reference (mm); an unstable segment counts its
errors as ``max_error``. Never terminates; truncated after ``segments`` steps.

Arguments: ``preset`` or ``params_file`` (wins), ``families`` (tuple of reference families),
``segment_duration`` (s), ``segments`` (steps per episode), ``control_period`` (s),
``force_limit`` (N, default :data:`falcon_twin.control.gains.FORCE_LIMIT`, the ellipse
experiment's), ``gravity_compensation``,
``saturation_weight`` (mm), ``instability_penalty`` (mm), ``max_error`` (m), ``encoder``
(SimBackend's encoder model, default ``"quadrature"``: the Fig 18 controller ran on the
original Falcon's board, which reads its encoders in quadrature, thesis 6.1 and NOTES;
``"single"`` is the prototype's single-channel encoder of thesis 5.4), ``backend_kwargs``.
``step`` puts the segment's figures in ``info``. The references an episode steps through do
not depend on the actions: :meth:`GainTuningEnv.segment_references` draws them for a seed and
:meth:`GainTuningEnv.evaluate_segment` runs one, with the figures of ``step`` (how
:func:`falcon_twin.experiments.tune.tune` runs segments on other processes).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from falcon_twin.backends.base import BackendError
from falcon_twin.control import (
    HapticController,
    PlatformEstimator,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
)
from falcon_twin.control.controller import run
from falcon_twin.control.gains import FORCE_LIMIT
from falcon_twin.control.trajectory import Trajectory
from falcon_twin.envs import gains as gain_box
from falcon_twin.envs.base import make_sim, resolve_robot
from falcon_twin.envs.references import FAMILIES, make_reference
from falcon_twin.params import FalconParams

__all__ = ["GainTuningEnv", "run_segment", "run_segment_reference", "summary_vector"]

_ERROR_CAP_MM = 1000.0
#: run_segment's shortcut of the error check: a period's time within _CHECK_DT (s) of k dt
#: moves a continuous reference slower than 1000 m/s by less than _CHECK_MARGIN (m)
_CHECK_DT = 1e-9
_CHECK_MARGIN = 1e-6


def run_segment(
    backend,
    params: FalconParams,
    trajectory: Trajectory,
    gains: dict,
    *,
    duration: float,
    skip: float = 0.0,
    force_limit: float,
    gravity_compensation: bool = False,
    max_error: float = 0.05,
    safety_config: SafetyConfig | None = None,
) -> dict:
    """Run the Fig 18 controller with ``gains`` along ``trajectory`` for ``duration`` s on an
    open, homed ``backend``; the figures leave out the first ``skip`` s (a lead-in).

    Returns ``rmse_mm`` (3,), ``rmse_norm_mm``, ``max_error_mm``, ``final_error_mm``,
    ``saturation`` (fraction of periods with ``|F|`` at the force limit or a duty at +-1),
    ``unstable`` (bool) and ``reason``. A run that e-stops, blows up or leaves the reference by
    more than ``max_error`` is stopped there and counted as unstable. ``safety_config``
    defaults to the ellipse experiment's limits with the default sphere fixture.

    The same figures as :func:`run_segment_reference` (tested equal), with less work per
    period: the reference for the error check is evaluated for all periods at once, on the
    grid ``k dt``; where the period's time is within :data:`_CHECK_DT` of ``k dt`` and the
    error is :data:`_CHECK_MARGIN` short of ``max_error``, the exact check (the reference at
    the period's own time) would pass too and is skipped. Norms are plain dot products."""
    safety = SafetyLayer(params, safety_config or _safety_config(params))
    dt = backend.control_period
    ctrl = _controller(params, dt, trajectory, gains, force_limit, gravity_compensation,
                       safety)
    n = int(round(duration / dt))
    grid, _ = trajectory(np.arange(n) * dt)  # the reference at the periods k dt, at once
    near = max_error - _CHECK_MARGIN
    period = iter(range(n))
    t0 = backend.read().time

    def left(state, _telemetry):  # the exact check of run_segment_reference, mostly skipped
        k = next(period)
        tk = state.time - t0
        xk = state.platform_xyz
        e = xk - grid[k]
        if abs(tk - k * dt) <= _CHECK_DT and math.sqrt(e.dot(e)) < near:
            return None
        e = xk - trajectory(tk)[0]
        if not math.sqrt(e.dot(e)) <= max_error:  # also for a non-finite position
            return _left(xk, max_error)
        return None

    return _segment(backend, ctrl, trajectory, duration, left, skip, force_limit, max_error)


def run_segment_reference(
    backend,
    params: FalconParams,
    trajectory: Trajectory,
    gains: dict,
    *,
    duration: float,
    skip: float = 0.0,
    force_limit: float,
    gravity_compensation: bool = False,
    max_error: float = 0.05,
    safety_config: SafetyConfig | None = None,
) -> dict:
    """:func:`run_segment` (same arguments and figures) with the plain error check every
    period, kept as the readable reference that its shortcut is tested against."""
    safety = SafetyLayer(params, safety_config or SafetyConfig(fixture=default_fixture(params)))
    ctrl = _controller(params, backend.control_period, trajectory, gains, force_limit,
                       gravity_compensation, safety)
    t0 = backend.read().time

    def left(state, _telemetry):
        x = state.platform_xyz
        if not np.all(np.isfinite(x)) or np.linalg.norm(x - trajectory(state.time - t0)[0]) \
                > max_error:
            return _left(x, max_error)
        return None

    return _segment(backend, ctrl, trajectory, duration, left, skip, force_limit, max_error)


def _left(x, max_error: float) -> str:
    """The reason a run stopped on leaving the reference."""
    if not np.isfinite(x).all():
        return "non-finite platform position"
    return f"left the reference by more than {max_error * 1e3:.0f} mm"


def _segment(backend, ctrl, trajectory, duration, until, skip, force_limit, max_error) -> dict:
    """The run of a segment (:func:`falcon_twin.control.run` from the backend's state, ended
    by the emergency stop or ``until``) and its figures."""
    try:
        log = run(backend, ctrl, duration, home=False, until=until)
    except BackendError as exc:
        return _unstable(max_error, f"simulation failed: {exc}")
    if log.stop_reason:  # an unstable run counts as if it sat at max_error all along
        return _unstable(max_error, log.stop_reason)
    t = log["time"] - log["time"][0]
    force = np.linalg.norm(log["force"], axis=1)
    duty = np.abs(log["applied"]).max(axis=1)
    return _figures(trajectory, t, log["platform_xyz"], force, duty, skip, force_limit)


def _safety_config(params: FalconParams) -> SafetyConfig:
    """The ellipse experiment's safety limits with the default sphere fixture. The fixture
    is checked when it is chosen (:func:`default_fixture` keeps the largest sphere that passes
    :func:`~falcon_twin.control.safety.check_fixture`), so the layers made from this config
    skip the check."""
    return SafetyConfig(fixture=default_fixture(params), check_fixture=False)


def _controller(params, dt, trajectory, gains, force_limit, gravity_compensation, safety):
    return HapticController(
        params, dt, trajectory, kp=gains["kp"], ki=gains["ki"], kd=gains["kd"],
        force_limit=force_limit, gravity_compensation=gravity_compensation, safety=safety,
    )


def _figures(trajectory, t, x, force, duty, skip, force_limit) -> dict:
    """The figures of a finished run: ``t`` (n,) s, ``x`` (n, 3) m, ``force`` (n,) N and
    ``duty`` (n,) largest duty magnitude per period."""
    sel = t >= skip
    x_ref, _ = trajectory(t[sel])
    err = (x[sel] - x_ref) * 1e3
    dist = np.linalg.norm(err, axis=-1)
    saturated = (force[sel] >= 0.999 * force_limit) | (duty[sel] >= 0.999)
    return {
        "rmse_mm": np.sqrt(np.mean(err**2, axis=0)),
        "rmse_norm_mm": float(np.sqrt(np.mean(dist**2))),
        "max_error_mm": float(dist.max()),
        "final_error_mm": float(dist[-1]),
        "saturation": float(np.mean(saturated)),
        "unstable": False,
        "reason": "",
    }


def _unstable(max_error: float, reason: str) -> dict:
    e = max_error * 1e3
    return {"rmse_mm": np.full(3, e / math.sqrt(3)), "rmse_norm_mm": e, "max_error_mm": e,
            "final_error_mm": e, "saturation": 1.0, "unstable": True, "reason": reason}


def summary_vector(figures: dict) -> np.ndarray:
    """The observation ``(7,)`` float32 of a segment's figures (see the module docstring)."""
    mm = np.concatenate([figures["rmse_mm"], [figures["max_error_mm"],
                                              figures["final_error_mm"]]])
    vec = np.concatenate([np.clip(mm, 0.0, _ERROR_CAP_MM),
                          [figures["saturation"], float(figures["unstable"])]])
    return vec.astype(np.float32)


class GainTuningEnv(gym.Env):
    """One step = one trajectory segment under the chosen gains; see the module docstring."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        preset: str = "original",
        params_file: str | None = None,
        *,
        families: tuple[str, ...] = ("random", "point_to_point"),
        segment_duration: float = 2.0,
        segments: int = 4,
        control_period: float = 1e-3,
        force_limit: float | None = None,
        gravity_compensation: bool = False,
        saturation_weight: float = 5.0,
        instability_penalty: float = 100.0,
        max_error: float = 0.05,
        encoder: str = "quadrature",
        backend_kwargs: dict | None = None,
        params=None,
    ) -> None:
        families = tuple(families)
        bad = [f for f in families if f not in FAMILIES]
        if not families or bad:
            raise ValueError(f"families must be a non-empty tuple of {', '.join(FAMILIES)}, "
                             f"got {families!r}")
        for name, value in (("segment_duration", segment_duration),
                            ("control_period", control_period), ("max_error", max_error)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        if not (isinstance(segments, int) and segments >= 1):
            raise ValueError(f"segments must be a positive integer, got {segments!r}")
        for name, value in (("saturation_weight", saturation_weight),
                            ("instability_penalty", instability_penalty)):
            if not value >= 0:
                raise ValueError(f"{name} must be non-negative, got {value!r}")
        self.params = resolve_robot(preset, params_file, params)
        self.families = families
        self.segment_duration = float(segment_duration)
        self.segments = int(segments)
        self.control_period = float(control_period)
        self.force_limit = float(FORCE_LIMIT if force_limit is None else force_limit)
        if not self.force_limit > 0:
            raise ValueError(f"force_limit must be positive, got {force_limit!r}")
        self.gravity_compensation = bool(gravity_compensation)
        self.saturation_weight = float(saturation_weight)
        self.instability_penalty = float(instability_penalty)
        self.max_error = float(max_error)
        n = len(gain_box.GAIN_NAMES)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        high = np.array([_ERROR_CAP_MM] * 5 + [1.0, 1.0], dtype=np.float32)
        self.observation_space = spaces.Box(np.zeros(7, dtype=np.float32), high,
                                            dtype=np.float32)
        self.backend = make_sim(self.params, self.control_period,
                                **{"encoder": encoder, **(backend_kwargs or {})})
        self.safety_config = _safety_config(self.params)
        # every segment starts from home (SimBackend.home resets the physics to its keyframe):
        # the start of the references, as the controller measures it
        self._start = PlatformEstimator(self.params).update(self.backend.home().theta1)
        self._k: int | None = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._k = 0
        return np.zeros(7, dtype=np.float32), {}

    def step(self, action):
        if self._k is None:
            raise RuntimeError("call reset() before step()")
        gains = gain_box.from_action(np.asarray(action, dtype=float).reshape(-1))
        family, traj = self._draw(self.np_random)
        obs, reward, info = self._evaluate(gains, family, traj)
        self._k += 1
        return obs, reward, False, self._k >= self.segments, info

    def segment_references(self, seed: int) -> list[tuple[str, Trajectory]]:
        """The ``(family, reference)`` of each of the ``segments`` steps of an episode reset
        with ``seed``, in order: the draws of :meth:`step`, which do not depend on the
        actions. With :meth:`evaluate_segment`, segments can be run apart (on other
        processes) with the figures of the episode."""
        rng, _ = seeding.np_random(seed)  # what gym.Env.reset(seed=seed) sets as np_random
        return [self._draw(rng) for _ in range(self.segments)]

    def evaluate_segment(self, action, family: str, trajectory: Trajectory):
        """``(observation, reward, info)`` of :meth:`step` for a segment drawn by
        :meth:`segment_references`; the episode's step counter is left alone."""
        gains = gain_box.from_action(np.asarray(action, dtype=float).reshape(-1))
        return self._evaluate(gains, family, trajectory)

    def _draw(self, rng: np.random.Generator) -> tuple[str, Trajectory]:
        family = self.families[int(rng.integers(len(self.families)))]
        return family, make_reference(family, self.params, rng, self.segment_duration,
                                      start=self._start)

    def _evaluate(self, gains: dict, family: str, traj: Trajectory):
        self.backend.home()
        fig = run_segment(
            self.backend, self.params, traj, gains, duration=self.segment_duration,
            force_limit=self.force_limit, gravity_compensation=self.gravity_compensation,
            max_error=self.max_error, safety_config=self.safety_config,
        )
        info = {"gains": gains, "family": family, **fig}
        return summary_vector(fig), self.reward(fig), info

    def reward(self, figures: dict) -> float:
        """The reward of a segment's figures (:func:`run_segment`; module docstring)."""
        return float(-(figures["rmse_norm_mm"] + self.saturation_weight * figures["saturation"]
                       + self.instability_penalty * float(figures["unstable"])))

    def close(self):
        if getattr(self, "backend", None) is not None:
            self.backend.close()

"""A simulated operator: a hand that moves the probe through the plan like a person.

Model (all parameters in :class:`OperatorConfig`, SI):

* **Aim.** For target ``k`` the operator aims at ``x*_k + bias + eps_k``: a systematic aiming
  bias (the urologist's perception of where the sample is differs from the real position, thesis
  introduction) plus a per-target scatter ``eps_k ~ N(0, aim_scatter^2 I)``. The default bias has
  norm 9.07 mm, chosen to match the freehand mean targeting error of 9.0 mm measured in a
  published phantom study (freehand 9.0 mm vs 1.0 mm with robot guidance).
* **Reach.** The hand's equilibrium point moves from the previous aim (the start position for
  the first reach) to the new aim along a rest-to-rest minimum-jerk profile
  ``s(u) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T`` (Flash and Hogan 1985), with
  ``T = reach_base_time + distance / reach_speed``.
* **Tremor.** Physiological tremor, 8-12 Hz: on each axis a sum of ``tremor_components``
  sinusoids with frequencies uniform in ``tremor_band`` and random phases, scaled so that the
  displacement of the equilibrium point has RMS ``tremor_rms``.
* **Hand impedance.** ``F = K (x_h - x) + B (v_h - v)`` with ``x_h, v_h`` the equilibrium point
  and its velocity (reach plus tremor), capped at ``|F| <= force_limit``.
* **Breakaway effort.** A person whose probe stays stuck at the last perforation when the next
  reach begins pushes harder until it breaks free: while the probe is still within
  ``effort_breakaway`` of where the last needle was fired and lags the equilibrium point by more
  than ``effort_deadband``, an effort force
  integrates the lag, ``dE/dt = effort_gain (x_h - x)`` (beyond the deadband); once the probe
  has broken free the effort relaxes with time constant ``effort_relax``. This is what releases
  a hold at the previous target; a probe that follows (transparent, guidance) never builds any.
* **Perforation.** After the reach's duration the operator fires the needle once the probe has
  settled (the speed of the low-passed velocity, time constant ``settle_filter``, below
  ``settle_speed`` for ``settle_time``), or after ``max_wait``;
  then keeps the hand still for ``fire_time`` before the next reach.

Randomness comes only from the ``numpy.random.Generator`` passed in.

The force is applied on the platform in MuJoCo by :class:`PlatformForce` (the simulator
backend's ``apply_force``, i.e. ``xfrc_applied`` of the ``platform`` body); the operator senses
the simulator's true platform position. This is the simulator-only part of the guidance
experiment. The
controller never sees it; on hardware the hand is real.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from falcon_twin.regions import norm

__all__ = ["OperatorConfig", "SimulatedOperator", "PlatformForce", "Perforation"]


@dataclass(frozen=True)
class OperatorConfig:
    """Parameters of :class:`SimulatedOperator` (SI: m, s, N)."""

    bias: tuple[float, float, float] = (0.006, -0.004, 0.0055)  # m, |bias| = 9.07 mm
    aim_scatter: float = 0.001  # m, standard deviation per axis of the per-target aim
    stiffness: float = 300.0  # N/m, hand/arm endpoint stiffness (relaxed grip)
    damping: float = 10.0  # N s/m
    force_limit: float = 10.0  # N
    tremor_rms: float = 0.00015  # m per axis, displacement of the equilibrium point
    tremor_band: tuple[float, float] = (8.0, 12.0)  # Hz
    tremor_components: int = 6
    reach_base_time: float = 0.4  # s
    reach_speed: float = 0.05  # m/s, mean speed term of the reach duration
    effort_gain: float = 3000.0  # N/(m s), integral of the lag beyond the deadband
    effort_deadband: float = 0.003  # m
    effort_breakaway: float = 0.003  # m
    effort_relax: float = 0.1  # s
    settle_speed: float = 0.005  # m/s
    settle_filter: float = 0.1  # s, time constant of the perceived speed
    settle_time: float = 0.25  # s
    max_wait: float = 2.5  # s after the reach ends
    fire_time: float = 0.3  # s

    def __post_init__(self):
        b = np.asarray(self.bias, dtype=float)
        if b.shape != (3,) or not np.all(np.isfinite(b)):
            raise ValueError(f"bias must be 3 finite numbers (m), got {self.bias!r}")
        object.__setattr__(self, "bias", tuple(float(v) for v in b))
        lo, hi = (float(v) for v in self.tremor_band)
        if not 0 < lo <= hi:
            raise ValueError(f"tremor_band must be (low, high) Hz with 0 < low <= high, got "
                             f"{self.tremor_band!r}")
        object.__setattr__(self, "tremor_band", (lo, hi))
        if not (isinstance(self.tremor_components, int) and self.tremor_components >= 1):
            raise ValueError(f"tremor_components must be a positive integer, got "
                             f"{self.tremor_components!r}")
        for f in fields(self):
            if f.name in ("bias", "tremor_band", "tremor_components"):
                continue
            v = float(getattr(self, f.name))
            positive = f.name in ("stiffness", "force_limit", "reach_speed", "settle_speed",
                                  "settle_filter", "effort_relax")
            if not math.isfinite(v) or v < 0 or (positive and v == 0):
                raise ValueError(f"{f.name} must be {'positive' if positive else 'non-negative'}"
                                 f", got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, v)

    def replace(self, **changes) -> OperatorConfig:
        valid = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise ValueError(f"unknown operator parameter {unknown[0]!r}; valid: "
                             f"{', '.join(sorted(valid))}")
        return OperatorConfig(**{**{f.name: getattr(self, f.name) for f in fields(self)},
                                 **changes})


@dataclass(frozen=True)
class Perforation:
    """One needle firing: the target index, when, and where the probe was (true, m)."""

    index: int
    time: float
    position: np.ndarray
    reach_start: float


@dataclass
class _Tremor:
    freq: np.ndarray  # (3, m) Hz
    phase: np.ndarray  # (3, m) rad
    amp: float  # m per component

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        arg = 2 * np.pi * self.freq * t + self.phase
        x = self.amp * np.sin(arg).sum(axis=1)
        v = self.amp * (2 * np.pi * self.freq * np.cos(arg)).sum(axis=1)
        return x, v


class SimulatedOperator:
    """The hand of :class:`OperatorConfig` working through ``targets`` ``(n, 3)`` (m).

    Call :meth:`reset` with the start time and position, then :meth:`update` once per control
    period with the true platform position and velocity; it returns the hand force (N) and,
    when the operator fires the needle this period, a :class:`Perforation`. ``index`` is the
    target the operator is working on: it moves on when the firing is over (``fire_time``
    after the perforation), which is when the system should switch to the next target.
    """

    def __init__(self, targets, rng: np.random.Generator,
                 config: OperatorConfig | None = None) -> None:
        t = np.asarray(targets, dtype=float)
        if t.ndim != 2 or t.shape[1] != 3 or len(t) == 0:
            raise ValueError(f"targets must be (n, 3), got shape {t.shape}")
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.targets = t
        self.rng = rng
        self.config = config or OperatorConfig()
        self.perforations: list[Perforation] = []
        self.phase = "idle"

    # -- set-up --------------------------------------------------------------------------------
    def reset(self, time: float, position) -> None:
        cfg = self.config
        n = len(self.targets)
        self.aims = (self.targets + np.asarray(cfg.bias)
                     + cfg.aim_scatter * self.rng.standard_normal((n, 3)))
        m = cfg.tremor_components
        lo, hi = cfg.tremor_band
        self.tremor = _Tremor(
            freq=self.rng.uniform(lo, hi, (3, m)),
            phase=self.rng.uniform(0.0, 2 * np.pi, (3, m)),
            amp=cfg.tremor_rms * math.sqrt(2.0 / m),  # RMS of m unit sines is sqrt(m/2)
        )
        self.perforations = []
        self.index = 0
        self.speed = 0.0
        self._v_seen = np.zeros(3)
        self._settled_for = 0.0
        self.effort = np.zeros(3)
        self._x_fired = None  # where the last needle was fired
        self.force = np.zeros(3)
        self._start_reach(float(time), np.asarray(position, dtype=float))

    def _start_reach(self, time: float, start: np.ndarray) -> None:
        cfg = self.config
        self.reach_from = start.copy()
        self.reach_to = self.aims[self.index]
        dist = float(norm(self.reach_to - self.reach_from))
        self.reach_start = time
        self.reach_duration = cfg.reach_base_time + dist / cfg.reach_speed
        self.phase = "reach"
        self._settled_for = 0.0

    @property
    def done(self) -> bool:
        return self.phase == "done"

    # -- the hand ------------------------------------------------------------------------------
    def equilibrium(self, time: float) -> tuple[np.ndarray, np.ndarray]:
        """Equilibrium point of the hand and its velocity at ``time`` (reach plus tremor)."""
        u = min(max((time - self.reach_start) / self.reach_duration, 0.0), 1.0)
        shape = 10 * u**3 - 15 * u**4 + 6 * u**5  # minimum jerk (Flash and Hogan)
        rate = (30 * u**2 - 60 * u**3 + 30 * u**4) / self.reach_duration
        d = self.reach_to - self.reach_from
        xt, vt = self.tremor(time)
        return self.reach_from + d * shape + xt, d * rate + vt

    def update(self, time: float, x, v, dt: float) -> tuple[np.ndarray, Perforation | None]:
        """Hand force ``(3,)`` N on the probe and the perforation of this period, if any."""
        cfg = self.config
        x = np.asarray(x, dtype=float)
        v = np.asarray(v, dtype=float)
        xh, vh = self.equilibrium(time)
        lag = xh - x
        stuck = (self._x_fired is not None
                 and float(norm(x - self._x_fired)) < cfg.effort_breakaway)
        if stuck and self.phase in ("reach", "settle"):
            n_lag = float(norm(lag))
            if n_lag > cfg.effort_deadband:
                self.effort = self.effort + cfg.effort_gain * lag * (
                    1.0 - cfg.effort_deadband / n_lag) * dt
        else:
            self.effort = self.effort * (1.0 - dt / (cfg.effort_relax + dt))
        n_eff = float(norm(self.effort))
        if n_eff > cfg.force_limit:
            self.effort = self.effort * (cfg.force_limit / n_eff)
        F = cfg.stiffness * lag + cfg.damping * (vh - v) + self.effort
        n = float(norm(F))
        if n > cfg.force_limit:
            F = F * (cfg.force_limit / n)
        self.force = F
        alpha = dt / (cfg.settle_filter + dt)
        self._v_seen += alpha * (v - self._v_seen)  # perceived motion: tremor averages out
        self.speed = float(norm(self._v_seen))
        event = None
        elapsed = time - self.reach_start
        if self.phase == "reach" and elapsed >= self.reach_duration:
            self.phase = "settle"
        if self.phase == "settle":
            self._settled_for = self._settled_for + dt if self.speed < cfg.settle_speed else 0.0
            if (self._settled_for >= cfg.settle_time
                    or elapsed >= self.reach_duration + cfg.max_wait):
                event = Perforation(self.index, time, x.copy(), self.reach_start)
                self.perforations.append(event)
                self._x_fired = x.copy()
                self.phase = "fire"
                self._fire_end = time + cfg.fire_time
        elif self.phase == "fire" and time >= self._fire_end:
            self.index += 1
            if self.index >= len(self.targets):
                self.phase = "done"
            else:
                self._start_reach(time, self.reach_to)
        return F, event


class PlatformForce:
    """Simulator-only: the operator's hand force on the platform, through the simulator
    backend's ``apply_force`` (``xfrc_applied`` of the platform body, base frame, at the
    platform point p). The force stays applied until changed.

    Raises ``ValueError`` for a backend without ``apply_force`` (on hardware the hand is real).
    """

    def __init__(self, backend) -> None:
        if not callable(getattr(backend, "apply_force", None)):
            raise ValueError(
                f"the simulated operator needs a simulator backend with apply_force(); "
                f"{type(backend).__name__} has none (on hardware the operator is a person)"
            )
        self.backend = backend

    def apply(self, force) -> None:
        self.backend.apply_force(np.asarray(force, dtype=float))

    def clear(self) -> None:
        self.backend.apply_force(np.zeros(3))

"""The designer's decision space: variables, bounds (a TOML file in mm and deg), and the rules
that turn a decision vector into a robot (joint ranges and masses that scale with the design).

Decision variables (SI inside, mm / deg in files):

============  =============================================================================
variable      meaning
============  =============================================================================
a, b, d       crank, rod length, half rod spacing (eq 5-7; ``2d`` is the knee arm)
r, pv0        motor radius and leg-frame offset (eq 8)
z             mounting offset: the cloud's base frame sits ``z`` above the robot base
              (Algorithm 1 line 9, eq 45), i.e. the cloud is evaluated at ``p + z e_z``;
              ``z >= 0`` (a negative z puts the cloud's centre behind the base plate)
knee_max      the designer's knee stop (largest ``theta2 - theta1``), optional; the optimized
              preset's 150 deg stop was such a choice; its bounds lie above the knee
              adapter's stop (the base's, 15 deg) and at most 180 deg (folded onto the crank)
c, s, phi     optional: knee offset (eq 5), parallelogram offset (eq 6), and a rotation of
              all three leg frames about z (added to the base's ``phi``, deg)
============  =============================================================================

Joint ranges of a design (:class:`Rules`), which are the motor's and which are clearances:

* ``theta1`` (actuated crank): the drive's stops (capstan sector and housing), fixed angles
  taken from the base parameters (the Falcon's -45..100 deg); they do not scale.
* ``theta2 - theta1`` low end: the knee adapter's stop near the stretched knee (a serial
  singularity, ``B_i = 0`` at 0 deg, eq 27), a fixed angle from the base (15 deg).
* ``theta2 - theta1`` high end (knee folded back onto the crank): link clearance. The folded
  rods pass the motor hub at a distance ``a sin(180 deg - rel)``; they touch it when that is below
  ``hub_clearance`` (10.4 mm: the original's 170 deg stop at a = 60 mm), so
  ``rel_max = 180 deg - asin(hub_clearance / a)``, capped by ``knee_max`` when it is a variable.
* ``theta3`` (parallelogram): link clearance. The two rods, ``2d`` apart, are
  ``2d sin(theta3)`` apart across; they touch at ``rod_clearance`` (12 mm: the original's
  30..150 deg at d = 12 mm), so ``theta3`` in ``[asin(t / 2d), 180 deg - asin(t / 2d)]``.

Masses scale with the links at the prototype's linear densities (the optimized preset's laser-cut
links: ``m_a / a`` and ``m_b / b``); the platform mass ``m_c`` stays the base's; the TRUS probe's
mass (``probe_mass``) is carried by the platform when ``Rules.probe`` is True.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from falcon_twin.params import FalconParams

__all__ = ["REQUIRED", "OPTIONAL", "VARIABLES", "DEFAULT_BOUNDS_MM", "Rules", "DesignSpace",
           "DesignSpaceError", "load_space", "parse_space"]

_MM = 1e-3
_DEG = math.pi / 180.0
#: variables every design space has (eq 45)
REQUIRED = ("a", "b", "d", "r", "pv0", "z")
#: variables a bounds file may add
OPTIONAL = ("knee_max", "c", "s", "phi")
VARIABLES = REQUIRED + OPTIONAL
_ANGLES = ("knee_max", "phi")

#: default bounds (mm, deg): Table 2's lengths, a wider z, the designer's knee stop
DEFAULT_BOUNDS_MM = {
    "a": (40.0, 150.0), "b": (60.0, 300.0), "d": (10.0, 40.0), "r": (20.0, 150.0),
    "pv0": (10.0, 100.0), "z": (50.0, 400.0), "knee_max": (110.0, 175.0),
}


class DesignSpaceError(ValueError):
    """A bounds file or a design vector is malformed; the message names the variable."""


@dataclass(frozen=True)
class Rules:
    """How a decision vector becomes a robot (see the module docstring); SI."""

    hub_clearance: float = 0.060 * math.sin(10.0 * _DEG)  # m: the original's 170 deg at a=60
    rod_clearance: float = 0.024 * math.sin(30.0 * _DEG)  # m: the original's 30 deg at d=12
    density_a: float = 0.060 / 0.140  # kg/m: the optimized preset's crank
    density_b: float = 0.020 / 0.140  # kg/m: the optimized preset's rods
    probe: bool = True  # the platform carries the TRUS probe (probe_mass)

    def __post_init__(self) -> None:
        for name in ("hub_clearance", "rod_clearance", "density_a", "density_b"):
            if not getattr(self, name) > 0:
                raise DesignSpaceError(f"rule {name} must be positive, got "
                                       f"{getattr(self, name)!r}")


@dataclass(frozen=True)
class DesignSpace:
    """Variables with bounds (SI: metres, radians), the base robot for the fixed fields and
    the rules. ``names`` is the order of the decision vector."""

    bounds: dict[str, tuple[float, float]]
    base: FalconParams = field(default_factory=lambda: FalconParams.preset("original"))
    rules: Rules = field(default_factory=Rules)

    def __post_init__(self) -> None:
        for n in REQUIRED:
            if n not in self.bounds:
                raise DesignSpaceError(f"bounds need variable {n!r}; required: "
                                       f"{', '.join(REQUIRED)}")
        for n, (lo, hi) in self.bounds.items():
            if n not in VARIABLES:
                raise DesignSpaceError(f"unknown variable {n!r}; valid: {', '.join(VARIABLES)}")
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise DesignSpaceError(f"bounds of {n} must be finite with low <= high, got "
                                       f"{_show(n, lo)}..{_show(n, hi)}")
            if n in ("a", "b", "d", "r") and lo <= 0:
                raise DesignSpaceError(f"{n} must stay positive, got a low bound of "
                                       f"{_show(n, lo)}")
        if self.bounds["z"][0] < 0:
            raise DesignSpaceError(
                f"z must be >= 0 mm, got a low bound of {_show('z', self.bounds['z'][0])}: z "
                "lifts the cloud's base frame above the robot's base plate, and a negative z "
                "puts the cloud's centre (and most poses) behind the plate, where the platform "
                "cannot go")
        if "knee_max" in self.bounds:
            lo, hi = self.bounds["knee_max"]
            stop = self.base.theta2_rel_range[0]
            if lo <= stop or hi > math.pi:
                raise DesignSpaceError(
                    f"knee_max must lie above the knee adapter's stop {_show('knee_max', stop)} "
                    f"and at most 180 deg (the rods folded back onto the crank), got "
                    f"{_show('knee_max', lo)}..{_show('knee_max', hi)}")
        if "d" in self.bounds and 2 * self.bounds["d"][0] <= self.rules.rod_clearance:
            raise DesignSpaceError(
                f"d's low bound {_show('d', self.bounds['d'][0])} leaves the rods no room: "
                f"2d must exceed the rod clearance {self.rules.rod_clearance / _MM:.1f} mm")
        if self.bounds["a"][0] <= self.rules.hub_clearance:
            raise DesignSpaceError(
                f"a's low bound {_show('a', self.bounds['a'][0])} is below the hub clearance "
                f"{self.rules.hub_clearance / _MM:.1f} mm")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n in VARIABLES if n in self.bounds)

    @property
    def lower(self) -> np.ndarray:
        return np.array([self.bounds[n][0] for n in self.names])

    @property
    def upper(self) -> np.ndarray:
        return np.array([self.bounds[n][1] for n in self.names])

    # -- the rules ------------------------------------------------------------------------
    def columns(self, X) -> dict[str, np.ndarray]:
        """Every variable as an array ``(n,)`` (fixed ones from the base), SI."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.names):
            raise DesignSpaceError(f"design vectors need {len(self.names)} entries "
                                   f"({', '.join(self.names)}), got shape {X.shape}")
        n = len(X)
        col = {name: X[:, i] for i, name in enumerate(self.names)}
        base = self.base
        col.setdefault("c", np.full(n, base.c))
        col.setdefault("s", np.full(n, base.s))
        col.setdefault("phi", np.zeros(n))
        col.setdefault("knee_max", np.full(n, math.pi))
        return col

    def joint_ranges(self, X) -> dict[str, np.ndarray]:
        """``theta1``, ``theta2_rel``, ``theta3`` ranges, each ``(n, 2)`` radians."""
        col = self.columns(X)
        n = len(col["a"])
        r = self.rules
        th1 = np.broadcast_to(np.array(self.base.theta1_range), (n, 2)).copy()  # the drive's
        knee_lo = np.full(n, self.base.theta2_rel_range[0])  # the adapter's stop
        fold = math.pi - np.arcsin(np.minimum(1.0, r.hub_clearance / col["a"]))  # clearance
        knee_hi = np.minimum(fold, col["knee_max"])
        t3 = np.arcsin(np.minimum(1.0, r.rod_clearance / (2.0 * col["d"])))  # clearance
        return {"theta1": th1, "theta2_rel": np.stack([knee_lo, knee_hi], axis=1),
                "theta3": np.stack([t3, math.pi - t3], axis=1)}

    def masses(self, X) -> dict[str, np.ndarray]:
        """``m_a``, ``m_b``, ``m_c`` (kg, ``(n,)``) and the payload carried by the platform."""
        col = self.columns(X)
        n = len(col["a"])
        payload = self.base.probe_mass if self.rules.probe else 0.0
        return {"m_a": self.rules.density_a * col["a"], "m_b": self.rules.density_b * col["b"],
                "m_c": np.full(n, self.base.m_c), "payload": np.full(n, payload)}

    def params(self, x, name: str = "design") -> FalconParams:
        """The robot of one decision vector ``x`` as a :class:`FalconParams` (its ``mount_z``
        is the design's z)."""
        x = np.asarray(x, dtype=float).reshape(1, -1)
        col = {k: float(v[0]) for k, v in self.columns(x).items()}
        rng = {k: tuple(float(v) for v in arr[0]) for k, arr in self.joint_ranges(x).items()}
        m = {k: float(v[0]) for k, v in self.masses(x).items()}
        phi = tuple(p + col["phi"] for p in self.base.phi)
        return self.base.replace(
            a=col["a"], b=col["b"], d=col["d"], r=col["r"], pv0=col["pv0"], c=col["c"],
            s=col["s"], phi=phi, m_a=m["m_a"], m_b=m["m_b"], theta1_range=rng["theta1"],
            theta2_rel_range=rng["theta2_rel"], theta3_range=rng["theta3"], name=name,
            mount_z=col["z"])

    def vector(self, params: FalconParams, z: float | None = None) -> np.ndarray:
        """The decision vector of an existing robot (``z`` default: its ``mount_z``); the
        knee stop is read from its range. Values outside the bounds are kept."""
        z = params.mount_z if z is None else z
        dphi = math.remainder(params.phi[0] - self.base.phi[0], 2 * math.pi)
        values = {"a": params.a, "b": params.b, "d": params.d, "r": params.r,
                  "pv0": params.pv0, "z": z, "knee_max": params.theta2_rel_range[1],
                  "c": params.c, "s": params.s, "phi": dphi}
        return np.array([values[n] for n in self.names])

    def with_bounds(self, **changes: tuple[float, float]) -> DesignSpace:
        return replace(self, bounds={**self.bounds, **changes})

    def to_toml(self) -> str:
        """The bounds as TOML text (mm, deg), loadable by :func:`load_space`."""
        lines = ["# falcon-twin design space: lengths in mm, angles in deg", "[bounds]"]
        for n in self.names:
            lo, hi = (_to_file(n, v) for v in self.bounds[n])
            lines.append(f"{n} = [{lo:.10g}, {hi:.10g}]")
        return "\n".join(lines) + "\n"


def _to_file(name: str, v: float) -> float:
    return v / _DEG if name in _ANGLES else v / _MM


def _show(name: str, v: float) -> str:
    return f"{_to_file(name, v):g} {'deg' if name in _ANGLES else 'mm'}"


def default_space(base: FalconParams | None = None, rules: Rules | None = None) -> DesignSpace:
    bounds = {n: tuple(v * (_DEG if n in _ANGLES else _MM) for v in lim)
              for n, lim in DEFAULT_BOUNDS_MM.items()}
    return DesignSpace(bounds, base or FalconParams.preset("original"), rules or Rules())


def load_space(path: str | Path | None = None, *, base: FalconParams | None = None,
               rules: Rules | None = None) -> DesignSpace:
    """A design space from a TOML file (``[bounds]``: ``name = [low, high]`` in mm or deg;
    optional ``[rules]``: ``hub_clearance_mm``, ``rod_clearance_mm``, ``density_a_kg_per_m``,
    ``density_b_kg_per_m``, ``probe``). ``None``: :data:`DEFAULT_BOUNDS_MM`."""
    if path is None:
        return default_space(base, rules)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such bounds file")
    return parse_space(path.read_text(), base=base, rules=rules, source=str(path))


def parse_space(text: str, *, base: FalconParams | None = None, rules: Rules | None = None,
                source: str = "bounds") -> DesignSpace:
    """A design space from TOML text (see :func:`load_space`); errors start with ``source``."""
    path = source
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignSpaceError(f"{path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"bounds", "rules"})
    if unknown:
        raise DesignSpaceError(f"{path}: unknown section or key {unknown[0]!r}; valid: "
                               "[bounds], [rules]")
    raw = data.get("bounds")
    if not isinstance(raw, dict):
        raise DesignSpaceError(f"{path}: needs a [bounds] section")
    bounds = {}
    for n, v in raw.items():
        if n not in VARIABLES:
            raise DesignSpaceError(f"{path}: unknown variable {n!r}; valid: {', '.join(VARIABLES)}")
        if (not isinstance(v, list) or len(v) != 2
                or not all(isinstance(e, int | float) and not isinstance(e, bool) for e in v)):
            unit = "deg" if n in _ANGLES else "mm"
            raise DesignSpaceError(f"{path}: {n} must be [low, high] in {unit}, got {v!r}")
        scale = _DEG if n in _ANGLES else _MM
        bounds[n] = (float(v[0]) * scale, float(v[1]) * scale)
    rule_kw = {}
    names = {"hub_clearance_mm": ("hub_clearance", _MM), "rod_clearance_mm": ("rod_clearance", _MM),
             "density_a_kg_per_m": ("density_a", 1.0), "density_b_kg_per_m": ("density_b", 1.0),
             "probe": ("probe", None)}
    raw_rules = data.get("rules", {})
    if not isinstance(raw_rules, dict):
        raise DesignSpaceError(f"{path}: [rules] must be a table, got {raw_rules!r}")
    for k, v in raw_rules.items():
        if k not in names:
            raise DesignSpaceError(f"{path}: unknown rule {k!r}; valid: {', '.join(names)}")
        field_name, scale = names[k]
        if scale is None:
            if not isinstance(v, bool):
                raise DesignSpaceError(f"{path}: [rules] {k} must be true or false, got {v!r}")
            rule_kw[field_name] = v
            continue
        unit = k.rsplit("_", 1)[-1] if k.endswith("_mm") else "kg/m"
        if (isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
                or not v > 0):
            raise DesignSpaceError(f"{path}: [rules] {k} must be a positive number in {unit}, "
                                   f"got {v!r}")
        rule_kw[field_name] = float(v) * scale
    try:
        r = replace(rules or Rules(), **rule_kw)
        return DesignSpace(bounds, base or FalconParams.preset("original"), r)
    except DesignSpaceError as exc:
        raise DesignSpaceError(f"{path}: {exc}") from None

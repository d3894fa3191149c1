"""Robot parameters: geometry, masses, drive and joint limits of a Falcon-type robot.

All fields are SI (metres, radians, kilograms, seconds, newtons, volts, ohms).
Files on disk are TOML in millimetres and degrees, because people read and type them.

Geometry uses the thesis's names (section 3.1, Fig 5 and 6, Table 1):

======  =====================================================================
field   meaning
======  =====================================================================
a       length of the motor-driven crank (link a), joint A to knee B
b       length of each parallelogram rod (link b)
c       offset of the knee frame along u (eq 5)
d       half spacing of the two rods, ``d = e``; the knee arm is ``2d`` (eq 5)
r       radial distance of the motor axis from the base centre (eq 8)
s       offset of the parallelogram along v (eq 6); ERRATA E4: +25 mm
pv0     offset of the leg frame along v (eq 8)
phi     the three leg angles phi_i of the leg frames about z (eq 8)
======  =====================================================================

Only ``a, b, 2d, r - c, pv0 - s`` affect the kinematics (ERRATA E4).
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

__all__ = ["FalconParams", "PRESETS"]

_rad = math.radians

# Fields stored in millimetres / degrees in TOML files; everything else is written as is.
_LENGTH_FIELDS = ("a", "b", "c", "d", "r", "s", "pv0", "probe_length", "mount_z")
_ANGLE_FIELDS = ("phi",)
_RANGE_FIELDS = ("theta1_range", "theta2_rel_range", "theta3_range")
_POSITIVE_FIELDS = (
    "a", "b", "d", "r", "m_a", "m_b", "m_c", "I_m", "cable_ratio",
    "encoder_counts_per_turn", "k_t", "R_m", "supply_voltage", "i_max", "probe_length",
    "probe_mass",
)
_NONNEGATIVE_FIELDS = ("c_d", "coulomb_friction")
_SECTIONS = {
    "geometry": ("a", "b", "c", "d", "r", "s", "pv0", "phi"),
    "masses": ("m_a", "m_b", "m_c", "probe_mass", "probe_length"),
    "drive": (
        "I_m", "c_d", "coulomb_friction", "cable_ratio", "encoder_counts_per_turn",
        "encoder_quadrature", "k_t", "R_m", "supply_voltage", "i_max",
    ),
    "limits": _RANGE_FIELDS,
    "placement": ("mount_z",),
}


@dataclass(frozen=True)
class FalconParams:
    """Immutable parameter set of a three-leg Falcon-type parallel robot, SI units.

    Construct with keywords in metres and radians, ``FalconParams(a=0.14, b=0.14, ...)``,
    from a preset, ``FalconParams.preset("optimized")``, or from a TOML file,
    ``FalconParams.load(path)``. ``replace(**changes)`` returns a modified copy.
    Defaults are the thesis's Table 1 geometry with ERRATA E4 (s = +25 mm).
    Invalid values raise ``ValueError`` naming the field and the value.
    """

    # --- geometry (Table 1, ERRATA E4) -------------------------------------------------
    a: float = 0.060
    b: float = 0.103
    c: float = 0.016
    d: float = 0.012
    r: float = 0.037
    s: float = 0.025
    pv0: float = 0.023
    # 7 pi/12, -pi/12, -9 pi/12 (Table 1), written in degrees so files round-trip bit-exactly
    phi: tuple[float, float, float] = (_rad(105.0), _rad(-15.0), _rad(-135.0))

    # --- masses (not in the thesis; plausible for the Falcon's plastic links) -----------
    m_a: float = 0.030  # kg, link a (crank), uniform rod along a
    m_b: float = 0.010  # kg, each rod of link b
    m_c: float = 0.100  # kg, platform plus payload (grip or probe adapter)
    probe_mass: float = 0.150  # kg, TRUS probe body (model built with probe=True)
    probe_length: float = 0.200  # m, TRUS probe length from the spherical joint

    # --- drive (thesis 5.2; motor side values, reflected through the cable ratio) ------
    I_m: float = 3.0e-6  # kg m^2, rotor inertia at the motor shaft
    c_d: float = 2.0e-6  # N m s/rad, viscous damping at the motor shaft
    coulomb_friction: float = 1.0e-3  # N m, dry friction at the motor shaft
    cable_ratio: float = 110.0 / 14.25  # motor turns per joint turn (capstan 7.72)
    encoder_counts_per_turn: int = 320  # counts per motor turn (single channel, rising edges)
    encoder_quadrature: bool = False  # True: direction from the second channel
    k_t: float = 0.030  # N m/A torque constant (= back-EMF constant, V s/rad)
    R_m: float = 8.0  # ohm, winding resistance
    supply_voltage: float = 30.0  # V, thesis 5.2
    i_max: float = 2.0  # A per channel, DFRobot 2x2A shield

    # --- joint limits (radians; thesis convention, theta2 absolute, rel = theta2 - theta1)
    # The Falcon's crank stops bound theta1; the knee cannot fold onto the crank (theta2 - theta1
    # stays between the stops of its adapter); the rods cannot fold onto the knee arm.
    # With these ranges the usable workspace of the original preset spans about +-0.1 m in x
    # and y and 0.04-0.18 m in z (Fig 12b quotes +-0.1 m and 0-0.15 m).
    theta1_range: tuple[float, float] = (_rad(-45), _rad(100))  # actuated crank stops
    theta2_rel_range: tuple[float, float] = (_rad(15), _rad(170))  # knee, passive
    theta3_range: tuple[float, float] = (_rad(30), _rad(150))  # parallelogram, passive

    # --- placement: the pose cloud's base frame sits mount_z above the robot base, so a pose
    # p of the cloud is the platform position p + mount_z e_z (Algorithm 1 line 9, eq 45;
    # the thesis's optimum has z = 100 mm). Kinematics ignores it; the designer records it.
    mount_z: float = 0.100

    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("phi", *_RANGE_FIELDS):
                object.__setattr__(self, f.name, tuple(float(v) for v in value))
            elif f.name == "encoder_counts_per_turn":
                if isinstance(value, float) and not value.is_integer():
                    raise ValueError(f"encoder_counts_per_turn must be an integer, got {value!r}")
                object.__setattr__(self, f.name, int(value))
            elif f.name == "encoder_quadrature":
                object.__setattr__(self, f.name, bool(value))
            elif f.name != "name":
                object.__setattr__(self, f.name, float(value))
        self._validate()

    # -- validation ---------------------------------------------------------------------
    def _validate(self) -> None:
        for f in fields(self):
            if f.name in ("name", "encoder_quadrature"):
                continue
            values = getattr(self, f.name)
            for v in values if isinstance(values, tuple) else (values,):
                if not math.isfinite(v):
                    raise _FieldError(f.name, values, "must be finite")
        for name in _POSITIVE_FIELDS:
            if getattr(self, name) <= 0:
                raise _FieldError(name, getattr(self, name), "must be positive")
        for name in _NONNEGATIVE_FIELDS:
            if getattr(self, name) < 0:
                raise _FieldError(name, getattr(self, name), "must be non-negative")
        if len(self.phi) != 3:
            raise ValueError(f"phi must hold three leg angles, got {self.phi!r}")
        wrapped = [math.remainder(p, 2 * math.pi) for p in self.phi]
        for i in range(3):
            for j in range(i + 1, 3):
                if abs(math.remainder(wrapped[i] - wrapped[j], 2 * math.pi)) < 1e-6:
                    raise ValueError(
                        f"phi holds a repeated leg angle: phi[{i}] = phi[{j}] = "
                        f"{math.degrees(wrapped[i]):.6g} deg in {self.phi!r}"
                    )
        for name in _RANGE_FIELDS:
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise _FieldError(name, (lo, hi), "must be (low, high) with low < high")
        lo, hi = self.theta3_range
        if lo < 0 or hi > math.pi:
            raise _FieldError("theta3_range", (lo, hi), "must lie within [0, pi]",
                              "must lie within [0, 180] deg")

    # -- derived quantities -----------------------------------------------------------------
    @property
    def m_p(self) -> float:
        """Moving mass lumped at the platform, ``3 m_b + m_c`` (eq 37)."""
        return 3.0 * self.m_b + self.m_c

    @property
    def counts_per_radian(self) -> float:
        """Encoder counts per radian of the actuated joint (motor counts times cable ratio)."""
        return self.encoder_counts_per_turn * self.cable_ratio / (2.0 * math.pi)

    @property
    def max_joint_torque(self) -> float:
        """Stall torque at the joint, N m: ``k_t * min(V/R, i_max) * cable ratio``."""
        return self.k_t * min(self.supply_voltage / self.R_m, self.i_max) * self.cable_ratio

    def replace(self, **changes) -> FalconParams:
        """A copy with some fields changed (SI units); unknown names raise ``ValueError``."""
        _check_keys(changes)
        return dataclasses.replace(self, **changes)

    # -- presets --------------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str) -> FalconParams:
        """One of :data:`PRESETS`: ``original``, ``novint`` or ``optimized``."""
        try:
            changes = PRESETS[name]
        except KeyError:
            raise ValueError(
                f"unknown preset {name!r}; valid presets: {', '.join(sorted(PRESETS))}"
            ) from None
        return cls(name=name, **changes)

    # -- files ----------------------------------------------------------------------------
    def to_toml(self) -> str:
        """This parameter set as TOML text in millimetres and degrees."""
        lines = [
            "# falcon-twin robot parameters: lengths in mm, angles in deg, other fields SI",
            f'name = "{self.name}"',
        ]
        for section, names in _SECTIONS.items():
            lines.append(f"\n[{section}]")
            for name in names:
                value = getattr(self, name)
                lines.append(f"{name} = {_format(_readable(name, value))}")
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml(cls, text: str) -> FalconParams:
        """Parse TOML text written by :meth:`to_toml` (mm, deg); sections are optional.
        Invalid values raise ``ValueError`` in the file's units (mm, deg)."""
        return cls._from_file_mapping(tomllib.loads(text))

    @classmethod
    def _from_file_mapping(cls, data: dict) -> FalconParams:
        """The parameters of a file's tables (TOML or JSON: the layout of :meth:`to_toml`)."""
        if not isinstance(data, dict):
            raise ValueError(f"a parameter file holds a table of parameters, got {data!r}")
        flat: dict = {}
        for key, value in data.items():
            if isinstance(value, dict):
                if key not in _SECTIONS:
                    raise ValueError(
                        f"unknown section [{key}]; valid sections: {', '.join(_SECTIONS)}"
                    )
                flat.update(value)
            else:
                flat[key] = value
        name = flat.pop("name", "custom")
        _check_keys(flat)
        try:
            return cls(name=str(name), **{k: _from_file_units(k, v) for k, v in flat.items()})
        except _FieldError as exc:
            raise ValueError(exc.in_file_units()) from None

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.to_toml())
        return path

    @classmethod
    def load(cls, path: str | Path) -> FalconParams:
        """A parameter file: TOML (:meth:`to_toml`'s layout) or, ending in ``.json``, the same
        tables as JSON; mm and degrees. Errors name the file and speak its units."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
            if path.suffix.lower() == ".json":
                return cls._from_file_mapping(json.loads(text))
            return cls.from_toml(text)
        except UnicodeDecodeError:
            raise ValueError(f"{path}: not a text file (parameter files are TOML or JSON)"
                             ) from None
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not valid TOML: {exc}") from None
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON: {exc}") from None
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    @classmethod
    def resolve(cls, spec: str | Path | FalconParams) -> FalconParams:
        """The one preset-or-file resolver (``--robot PRESET_OR_FILE`` on the command line): a
        preset name (:data:`PRESETS`), a parameter file (:meth:`load`: TOML or JSON, mm and
        degrees), or a FalconParams (returned as is). Anything else raises ``ValueError``
        naming the presets."""
        if isinstance(spec, FalconParams):
            return spec
        if str(spec) in PRESETS:
            return cls.preset(str(spec))
        if Path(spec).is_file():
            return cls.load(spec)
        raise ValueError(
            f"{str(spec)!r} is neither a preset ({', '.join(sorted(PRESETS))}) nor a file"
        )


class _FieldError(ValueError):
    """An invalid field: the message in SI (as constructed), :meth:`in_file_units` in the
    units of a parameter file (mm, deg)."""

    def __init__(self, name: str, value, rule: str, file_rule: str | None = None) -> None:
        self.name, self.value, self.rule, self.file_rule = name, value, rule, file_rule or rule
        super().__init__(f"{name} {rule}, got {value!r}")

    def in_file_units(self) -> str:
        value = self.value
        if self.name in _LENGTH_FIELDS:
            shown = f"{_format(round(value * 1000.0, 10))} mm"
        elif self.name in _ANGLE_FIELDS or self.name in _RANGE_FIELDS:
            shown = f"{_format([round(math.degrees(v), 10) for v in value])} deg"
        else:
            shown = repr(value)
        return f"{self.name} {self.file_rule}, got {shown}"


def _check_keys(mapping: dict) -> None:
    valid = {f.name for f in fields(FalconParams)}
    unknown = sorted(set(mapping) - valid)
    if unknown:
        raise ValueError(
            f"unknown parameter {unknown[0]!r}; valid parameters: {', '.join(sorted(valid))}"
        )


def _to_file_units(name: str, value):
    if name in _LENGTH_FIELDS:
        return value * 1000.0
    if name in _ANGLE_FIELDS or name in _RANGE_FIELDS:
        return [math.degrees(v) for v in value]
    return value


def _from_file_units(name: str, value):
    if name in _LENGTH_FIELDS:
        return _number(name, value) / 1000.0
    if name in _ANGLE_FIELDS or name in _RANGE_FIELDS:
        if not isinstance(value, list):
            raise ValueError(f"{name} must be a list of angles in degrees, got {value!r}")
        return tuple(math.radians(_number(name, v)) for v in value)
    return value


def _readable(name: str, value):
    """File-unit value, rounded to 10 digits where that still loads back bit-identically."""
    file_value = _to_file_units(name, value)
    if isinstance(value, bool) or not isinstance(value, float | tuple):
        return file_value
    rounded = (
        [round(v, 10) for v in file_value]
        if isinstance(file_value, list)
        else round(file_value, 10)
    )
    loaded = _from_file_units(name, rounded)
    original = tuple(value) if isinstance(value, tuple) else value
    return rounded if loaded == original else file_value


def _number(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


def _format(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_format(v) for v in value) + "]"
    return repr(value)


# Presets, as changes to the defaults (SI). See the module docstring and ERRATA E4.
PRESETS: dict[str, dict] = {
    # Table 1 of the thesis with ERRATA E4 (s = +25 mm instead of -25 mm).
    "original": {},
    # The published Falcon constants (libnifalcon), translated to the thesis's names (ERRATA).
    "novint": {
        "a": 0.060,
        "b": 0.1025,
        "c": 0.01443,
        "d": 0.01125,
        "r": 0.040,
        "pv0": 0.02309,
        "s": 0.025,
        "encoder_counts_per_turn": 1280,
        "encoder_quadrature": True,
    },
    # The thesis's optimum (section 4.4): a=140, b=140, d=30, r=90, pv0=50 mm; c, s, phi original.
    "optimized": {
        "a": 0.140,
        "b": 0.140,
        "d": 0.030,
        "r": 0.090,
        "pv0": 0.050,
        "m_a": 0.060,
        "m_b": 0.020,
        # With the longer links a knee folded past about 152 deg crosses the parallel
        # singularity on the axis (z about 65 mm): unpowered under gravity the platform fell
        # into the other assembly mode. A 150 deg knee stop leaves no configuration of the other
        # mode (det A_r > 0) within the joint ranges (2e6 random points checked).
        "theta2_rel_range": (_rad(15), _rad(150)),
    },
}

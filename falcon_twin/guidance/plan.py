"""Biopsy plans: the probe positions (and probe axes) the operator must reach, in the robot base
frame, read from a file or generated from the systematic 12-core template, and validated against
the robot's usable workspace.

Frames and units: positions are the platform point in the robot base frame (metres inside, mm in
files); ``z`` is the mean longitudinal axis of the probe (thesis 2.1 and 4.2: the base frame is
the average frame of the tracked probe poses), ``x`` and ``y`` the robot's main displacement
axes. A target's ``axis`` is the unit direction of the probe's longitudinal axis the operator
should reach; the robot has three translational DOF and the probe turns in a passive spherical
joint (thesis 5.1), so the axis is carried for display and logging, never actuated.

The 12-core template (:func:`twelve_core`) is the standard systematic scheme: on each side
(left, right) of the gland, three levels from base to apex, each with a parasagittal (medial) and
a lateral core. Its targets are probe positions, laid out on a grid about a centre (default
:func:`falcon_twin.workspace.home_position`): left/right and medial/lateral along ``x``, base to
apex along ``z``, lateral cores a little deeper along ``y``; lateral cores tilt the probe axis
outwards. The default spacings give a 36 mm x 6 mm x 24 mm box, the size of a 40 cc gland.

File formats (lengths in mm):

TOML::

    name = "patient 12"
    [[target]]
    name = "R-base-lat"
    position = [18.0, 3.0, 138.3]   # mm, robot base frame
    axis = [0.17, 0.0, 0.98]        # optional, default [0, 0, 1]; normalised on load

    [[region]]                      # optional forbidden regions (fixtures.py), any number
    type = "sphere"                 # "sphere": center, radius | "box": low, high |
    center = [0.0, 1.5, 132.8]      # "halfspace": point, normal (forbidden where
    radius = 2.5                    #  (x - point) . normal < 0)

CSV (header required; the axis columns are optional; no regions)::

    name,x,y,z,ax,ay,az
    R-base-lat,18.0,3.0,138.3,0.17,0.0,0.98
"""

from __future__ import annotations

import csv
import io
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from falcon_twin import kinematics, workspace
from falcon_twin.params import FalconParams
from falcon_twin.regions import Box, HalfSpace, Region, Sphere

__all__ = [
    "PlanError",
    "Target",
    "BiopsyPlan",
    "TargetProblem",
    "DEFAULT_DET_MARGIN",
    "DEFAULT_CLEARANCE",
    "twelve_core",
    "load_plan",
    "check_plan",
    "validate_plan",
]

#: singularity margin on |det A_r| for targets: twice the workspace's own margin
DEFAULT_DET_MARGIN = 2.0 * workspace.DET_MARGIN
#: radius (m) of the ball about each target that must be usable too (overshoot, tremor)
DEFAULT_CLEARANCE = 0.005
_Z = np.array([0.0, 0.0, 1.0])


class PlanError(ValueError):
    """A biopsy plan is malformed or has targets the robot cannot use; the message names each
    offending target with its position and the reason."""


@dataclass(frozen=True)
class Target:
    """One planned perforation: ``position`` (3,) m in the base frame, ``axis`` (3,) unit."""

    name: str
    position: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: _Z.copy())

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.strip():
            raise PlanError(f"target name must be a non-empty string, got {self.name!r}")
        p = np.asarray(self.position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise PlanError(f"target {self.name!r}: position must be 3 finite numbers, got "
                            f"{self.position!r}")
        a = np.asarray(self.axis, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise PlanError(f"target {self.name!r}: axis must be 3 finite numbers, got "
                            f"{self.axis!r}")
        n = float(np.linalg.norm(a))
        if n < 1e-9:
            raise PlanError(f"target {self.name!r}: axis must be non-zero, got {a.tolist()}")
        object.__setattr__(self, "position", p)
        object.__setattr__(self, "axis", a / n)

    @property
    def position_mm(self) -> str:
        return "(" + ", ".join(f"{v * 1e3:.2f}" for v in self.position) + ") mm"


@dataclass(frozen=True)
class BiopsyPlan:
    """An ordered list of :class:`Target` (the order of the perforations)."""

    targets: tuple[Target, ...]
    name: str = "plan"
    regions: tuple[Region, ...] = ()  # forbidden regions of this plan (may be empty)

    def __post_init__(self):
        regions = tuple(self.regions)
        for r in regions:
            if not isinstance(r, Region):
                raise PlanError(f"plan {self.name!r}: regions must be Region objects, got {r!r}")
        object.__setattr__(self, "regions", regions)
        targets = tuple(self.targets)
        if not targets:
            raise PlanError(f"plan {self.name!r} holds no target")
        for t in targets:
            if not isinstance(t, Target):
                raise PlanError(f"plan {self.name!r}: targets must be Target, got {t!r}")
        seen = set()
        for t in targets:
            if t.name in seen:
                raise PlanError(f"plan {self.name!r}: target name {t.name!r} is repeated")
            seen.add(t.name)
        object.__setattr__(self, "targets", targets)

    def __len__(self) -> int:
        return len(self.targets)

    def __iter__(self):
        return iter(self.targets)

    def __getitem__(self, k) -> Target:
        return self.targets[k]

    @property
    def positions(self) -> np.ndarray:
        """``(n, 3)`` m."""
        return np.stack([t.position for t in self.targets])

    @property
    def axes(self) -> np.ndarray:
        """``(n, 3)`` unit vectors."""
        return np.stack([t.axis for t in self.targets])

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.targets]

    def subset(self, n: int) -> BiopsyPlan:
        """The first ``n`` targets (short runs, tests)."""
        if not 1 <= n <= len(self):
            raise PlanError(f"subset size must be in [1, {len(self)}], got {n!r}")
        return BiopsyPlan(self.targets[:n], name=f"{self.name}[:{n}]", regions=self.regions)

    # -- files ------------------------------------------------------------------------------
    def to_toml(self) -> str:
        lines = ["# falcon-twin biopsy plan: positions in mm, robot base frame",
                 f"name = {_toml_str(self.name)}"]
        for t in self.targets:
            lines += [
                "", "[[target]]", f"name = {_toml_str(t.name)}",
                "position = ["
                + ", ".join(repr(round(float(v) * 1e3, 6)) for v in t.position) + "]",
                "axis = [" + ", ".join(repr(round(float(v), 9)) for v in t.axis) + "]",
            ]
        for r in self.regions:
            lines += ["", "[[region]]"] + [f"{k} = {v}" for k, v in _region_to_toml(r)]
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["name", "x", "y", "z", "ax", "ay", "az"])
        for t in self.targets:
            w.writerow([t.name, *(round(float(v) * 1e3, 6) for v in t.position),
                        *(round(float(v), 9) for v in t.axis)])
        return buf.getvalue()

    def save(self, path: str | Path) -> Path:
        """Write TOML (``.toml``) or CSV (``.csv``), mm."""
        path = Path(path)
        if path.suffix.lower() == ".toml":
            path.write_text(self.to_toml())
        elif path.suffix.lower() == ".csv":
            if self.regions:
                raise PlanError(f"plan {self.name!r} has forbidden regions, which CSV cannot "
                                "hold: save it as .toml")
            path.write_text(self.to_csv())
        else:
            raise PlanError(f"plan file must end in .toml or .csv, got {str(path)!r}")
        return path


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


# -- the 12-core template -------------------------------------------------------------------
def twelve_core(
    center=None,
    params: FalconParams | None = None,
    *,
    medial: float = 0.008,
    lateral: float = 0.018,
    lateral_depth: float = 0.003,
    level_spacing: float = 0.012,
    lateral_tilt: float = math.radians(10.0),
    name: str = "12-core",
) -> BiopsyPlan:
    """The systematic 12-core scheme as probe positions about ``center`` (m, base frame).

    ``center`` defaults to :func:`falcon_twin.workspace.home_position` of ``params``.
    Per side (``R`` = +x, ``L`` = -x) and level (``base`` at ``+level_spacing`` along z, ``mid``,
    ``apex`` at ``-level_spacing``): a medial core at ``|x| = medial`` and a lateral core at
    ``|x| = lateral`` shifted ``lateral_depth`` along +y, whose probe axis tilts outwards by
    ``lateral_tilt`` (rad) about y. The order is the usual clinical one: right side base to
    apex, medial then lateral, then the left side.
    """
    if center is None:
        if params is None:
            raise PlanError("twelve_core needs a center or params (to use the home position)")
        center = workspace.home_position(params)
    c = np.asarray(center, dtype=float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise PlanError(f"template center must be 3 finite numbers, got {center!r}")
    for label, v in (("medial", medial), ("lateral", lateral), ("level_spacing", level_spacing)):
        if not (math.isfinite(v) and v > 0):
            raise PlanError(f"template {label} must be positive, got {v!r}")
    if not lateral > medial:
        raise PlanError(f"template lateral ({lateral!r}) must exceed medial ({medial!r})")
    targets = []
    for side, sx in (("R", 1.0), ("L", -1.0)):
        for level, dz in (("base", level_spacing), ("mid", 0.0), ("apex", -level_spacing)):
            for kind, dx, dy, tilt in (("med", medial, 0.0, 0.0),
                                       ("lat", lateral, lateral_depth, lateral_tilt)):
                pos = c + np.array([sx * dx, dy, dz])
                axis = np.array([sx * math.sin(tilt), 0.0, math.cos(tilt)])
                targets.append(Target(f"{side}-{level}-{kind}", pos, axis))
    return BiopsyPlan(tuple(targets), name=name)


# -- loading ---------------------------------------------------------------------------------
def load_plan(path: str | Path) -> BiopsyPlan:
    """Read a plan from TOML or CSV (mm); errors name the file, the target and the field."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"plan file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".toml":
            return _from_toml(text, path.stem)
        if path.suffix.lower() == ".csv":
            return _from_csv(text, path.stem)
    except PlanError as exc:
        raise PlanError(f"{path}: {exc}") from None
    raise PlanError(f"plan file must end in .toml or .csv, got {str(path)!r}")


def _mm_vector(label: str, value) -> np.ndarray:
    if not isinstance(value, list) or len(value) != 3 or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        raise PlanError(f"{label} must be a list of 3 numbers, got {value!r}")
    return np.asarray(value, dtype=float)


def _from_toml(text: str, default_name: str) -> BiopsyPlan:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"name", "target", "region"})
    if unknown:
        raise PlanError(f"unknown key {unknown[0]!r}; valid keys: name, target, region")
    rows = data.get("target")
    if not isinstance(rows, list) or not rows:
        raise PlanError("no [[target]] tables")
    targets = []
    for k, row in enumerate(rows):
        label = f"target {k + 1} ({row.get('name', '?')!r})"
        extra = sorted(set(row) - {"name", "position", "axis"})
        if extra:
            raise PlanError(f"{label}: unknown key {extra[0]!r}; valid keys: name, position, axis")
        if "position" not in row:
            raise PlanError(f"{label}: missing 'position' (mm)")
        pos = _mm_vector(f"{label} position", row["position"]) * 1e-3
        axis = _mm_vector(f"{label} axis", row["axis"]) if "axis" in row else _Z.copy()
        targets.append(Target(str(row.get("name", f"T{k + 1}")), pos, axis))
    region_rows = data.get("region", [])
    if not isinstance(region_rows, list):
        raise PlanError("'region' must be [[region]] tables")
    regions = tuple(_region_from_toml(k, row) for k, row in enumerate(region_rows))
    return BiopsyPlan(tuple(targets), name=str(data.get("name", default_name)), regions=regions)


_REGION_KEYS = {
    "sphere": ("center", "radius"),
    "box": ("low", "high"),
    "halfspace": ("point", "normal"),
}


def _region_from_toml(k: int, row: dict) -> Region:
    label = f"region {k + 1}"
    kind = row.get("type")
    if kind not in _REGION_KEYS:
        raise PlanError(f"{label}: type must be one of {', '.join(_REGION_KEYS)}, got {kind!r}")
    keys = _REGION_KEYS[kind]
    extra = sorted(set(row) - {"type", *keys})
    if extra:
        raise PlanError(f"{label} ({kind}): unknown key {extra[0]!r}; valid keys: type, "
                        f"{', '.join(keys)}")
    for key in keys:
        if key not in row:
            raise PlanError(f"{label} ({kind}): missing {key!r}")
    try:
        if kind == "sphere":
            r = row["radius"]
            if isinstance(r, bool) or not isinstance(r, int | float):
                raise PlanError(f"{label} (sphere): radius must be a number (mm), got {r!r}")
            return Sphere(_mm_vector(f"{label} center", row["center"]) * 1e-3, r * 1e-3)
        if kind == "box":
            return Box(_mm_vector(f"{label} low", row["low"]) * 1e-3,
                       _mm_vector(f"{label} high", row["high"]) * 1e-3)
        return HalfSpace(_mm_vector(f"{label} point", row["point"]) * 1e-3,
                         _mm_vector(f"{label} normal", row["normal"]))
    except PlanError:
        raise
    except ValueError as exc:
        raise PlanError(f"{label} ({kind}): {exc}") from None


def _region_to_toml(r: Region) -> list[tuple[str, str]]:
    def mm(v):
        return "[" + ", ".join(repr(round(float(x) * 1e3, 6)) for x in v) + "]"

    if isinstance(r, Sphere):
        return [("type", '"sphere"'), ("center", mm(r.center)),
                ("radius", repr(round(r.radius * 1e3, 6)))]
    if isinstance(r, Box):
        return [("type", '"box"'), ("low", mm(r.low)), ("high", mm(r.high))]
    if isinstance(r, HalfSpace):
        return [("type", '"halfspace"'), ("point", mm(r.point)),
                ("normal", "[" + ", ".join(repr(round(float(x), 9)) for x in r.normal_out)
                 + "]")]
    raise PlanError(f"cannot write region {r!r} to TOML")


def _from_csv(text: str, default_name: str) -> BiopsyPlan:
    reader = csv.DictReader(io.StringIO(text))
    cols = [c.strip() for c in (reader.fieldnames or [])]
    missing = [c for c in ("name", "x", "y", "z") if c not in cols]
    if missing:
        raise PlanError(f"CSV header must hold name,x,y,z[,ax,ay,az]; missing {missing[0]!r} "
                        f"in {cols!r}")
    has_axis = all(c in cols for c in ("ax", "ay", "az"))
    targets = []
    for k, raw in enumerate(reader):
        row = {(key or "").strip(): (v or "").strip() for key, v in raw.items()}
        label = f"row {k + 2} ({row.get('name') or '?'!r})"
        try:
            pos = np.array([float(row[c]) for c in "xyz"]) * 1e-3
            axis = np.array([float(row[c]) for c in ("ax", "ay", "az")]) if has_axis else _Z
        except ValueError:
            raise PlanError(f"{label}: x, y, z (and ax, ay, az) must be numbers") from None
        targets.append(Target(row["name"] or f"T{k + 1}", pos, axis))
    if not targets:
        raise PlanError("no target rows")
    return BiopsyPlan(tuple(targets), name=default_name)


# -- validation ------------------------------------------------------------------------------
@dataclass(frozen=True)
class TargetProblem:
    """Why one target cannot be used."""

    index: int
    name: str
    position: np.ndarray
    reason: str

    def __str__(self) -> str:
        mm = ", ".join(f"{v * 1e3:.2f}" for v in self.position)
        return f"target {self.index + 1} {self.name!r} at ({mm}) mm: {self.reason}"


def _reason(params: FalconParams, xyz: np.ndarray, det_margin: float, sign: float,
            z_min: float) -> str | None:
    """Why ``xyz`` is not usable (None when it is), in words."""
    try:
        kinematics.inverse_point(params, xyz, check_limits=True)
    except kinematics.UnreachableError as exc:
        return str(exc).split(": ", 1)[-1]
    if not xyz[2] > z_min:
        return f"z = {xyz[2] * 1e3:.2f} mm is not in front of the base (z > {z_min * 1e3:g} mm)"
    det = float(kinematics.det_Ar(params, xyz))
    if np.sign(det) != sign:
        return (f"det A_r = {det:.4f} has the sign of the other assembly mode (beyond a "
                "parallel singularity, eqs 22-26)")
    if abs(det) < det_margin:
        return (f"|det A_r| = {abs(det):.4f} < margin {det_margin:g}: too close to a parallel "
                "singularity (eqs 22-26)")
    return None


def _ball(n: int = 26) -> np.ndarray:
    """Unit directions: the 26 neighbours of a cube (faces, edges, corners), normalised."""
    g = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                  if (i, j, k) != (0, 0, 0)], dtype=float)
    return g / np.linalg.norm(g, axis=1, keepdims=True)


def check_plan(
    plan: BiopsyPlan,
    params: FalconParams,
    *,
    det_margin: float = DEFAULT_DET_MARGIN,
    clearance: float = DEFAULT_CLEARANCE,
    z_min: float = 0.0,
) -> list[TargetProblem]:
    """Every target's problem (empty list when the whole plan is usable).

    A target is usable when it and the 26 points at ``clearance`` (m) around it are usable
    workspace (:func:`falcon_twin.workspace.usable`: reachable within the joint limits, in
    front of the base, in the working assembly mode) with ``|det A_r| >= det_margin``, and it
    lies outside the plan's forbidden regions."""
    if not (math.isfinite(det_margin) and det_margin >= workspace.DET_MARGIN):
        raise ValueError(f"det_margin must be >= workspace.DET_MARGIN = "
                         f"{workspace.DET_MARGIN}, got {det_margin!r}")
    if not (math.isfinite(clearance) and clearance >= 0):
        raise ValueError(f"clearance must be non-negative, got {clearance!r}")
    sign = float(np.sign(kinematics.det_Ar(params, workspace.home_position(params))))
    problems = []
    dirs = _ball()
    for k, t in enumerate(plan):
        reason = _reason(params, t.position, det_margin, sign, z_min)
        for j, r in enumerate(plan.regions):
            if reason is None and r.contains(t.position):
                reason = (f"inside forbidden region {j + 1} ({type(r).__name__}, "
                          f"{-r.signed_distance(t.position) * 1e3:.2f} mm deep)")
        if reason is None and clearance > 0:
            pts = t.position + clearance * dirs
            ok = workspace.usable(params, pts, z_min=z_min, det_margin=det_margin,
                                  mode_sign=sign)
            if not ok.all():
                bad = pts[~ok][0]
                why = _reason(params, bad, det_margin, sign, z_min)
                mm = ", ".join(f"{v * 1e3:.2f}" for v in bad)
                reason = (f"less than the clearance {clearance * 1e3:g} mm from the edge of the "
                          f"usable workspace: ({mm}) mm is not usable ({why})")
        if reason is not None:
            problems.append(TargetProblem(k, t.name, t.position, reason))
    return problems


def validate_plan(plan: BiopsyPlan, params: FalconParams, **kwargs) -> BiopsyPlan:
    """``plan`` itself when every target is usable (see :func:`check_plan`), else
    :class:`PlanError` listing every unusable target with its position and the reason."""
    problems = check_plan(plan, params, **kwargs)
    if problems:
        lines = "\n  ".join(str(p) for p in problems)
        raise PlanError(
            f"plan {plan.name!r}: {len(problems)} of {len(plan)} targets cannot be used with "
            f"robot {params.name!r}:\n  {lines}"
        )
    return plan

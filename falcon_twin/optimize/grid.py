"""Parameter grids of Algorithm 1 over ``[a, b, d, r, pv0, z]`` (eq 45; Tables 2 and 3).

A :class:`Grid` holds one sorted array of values per parameter, in metres. It enumerates the
Cartesian product in the order of Algorithm 1's nested loops (``a`` outermost, ``z``
innermost): flat index ``k`` <-> ``np.unravel_index(k, grid.shape)``.

Grid files (TOML or JSON) give each parameter in millimetres either as a range,
``a = {min = 60, max = 150, step = 10}`` (inclusive of ``max`` when it lies on the step), or as
a list of values, ``z = [100, 150]``. All six parameters are required.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["PARAM_NAMES", "Grid", "GridFormatError", "TABLE2", "TABLE3", "GRID_PRESETS",
           "load_grid", "resolve_grid"]

#: the optimisation parameters of eq 45, in the order of Algorithm 1's loops
PARAM_NAMES = ("a", "b", "d", "r", "pv0", "z")
_MM = 1e-3


class GridFormatError(ValueError):
    """A grid file or grid specification is malformed; the message names the parameter."""


@dataclass(frozen=True)
class Grid:
    """Values (metres) of each parameter of eq 45; the grid is their Cartesian product."""

    a: np.ndarray
    b: np.ndarray
    d: np.ndarray
    r: np.ndarray
    pv0: np.ndarray
    z: np.ndarray
    name: str = "custom"

    def __post_init__(self) -> None:
        for n in PARAM_NAMES:
            v = np.atleast_1d(np.asarray(getattr(self, n), dtype=float))
            if v.ndim != 1 or v.size == 0:
                raise GridFormatError(f"grid parameter {n} needs at least one value, got {v!r}")
            if not np.all(np.isfinite(v)):
                raise GridFormatError(f"grid parameter {n} has non-finite values {v.tolist()}")
            if n != "z" and np.any(v <= 0):
                raise GridFormatError(
                    f"grid parameter {n} must be positive (lengths), got "
                    f"{(v / _MM).round(6).tolist()} mm"
                )
            if np.any(np.diff(v) <= 0):
                raise GridFormatError(
                    f"grid parameter {n} values must be strictly increasing, got "
                    f"{(v / _MM).round(6).tolist()} mm"
                )
            v.setflags(write=False)
            object.__setattr__(self, n, v)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(getattr(self, n).size for n in PARAM_NAMES)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    def values(self) -> dict[str, np.ndarray]:
        return {n: getattr(self, n) for n in PARAM_NAMES}

    def point(self, k: int) -> dict[str, float]:
        """Parameter values (metres) of flat index ``k`` (Algorithm 1 order)."""
        idx = np.unravel_index(int(k), self.shape)
        return {n: float(getattr(self, n)[i]) for n, i in zip(PARAM_NAMES, idx, strict=True)}

    def points(self) -> np.ndarray:
        """All parameter sets ``(size, 6)`` metres, in Algorithm 1 order."""
        mesh = np.meshgrid(*(getattr(self, n) for n in PARAM_NAMES), indexing="ij")
        return np.stack([m.ravel() for m in mesh], axis=-1)

    def subgrid(self, **slices) -> Grid:
        """A grid keeping ``values[slice]`` of the named parameters (used to split work)."""
        vals = self.values()
        for n, sl in slices.items():
            if n not in vals:
                raise GridFormatError(f"unknown grid parameter {n!r}; valid: {PARAM_NAMES}")
            vals[n] = vals[n][sl]
        return Grid(**vals, name=self.name)

    def to_dict_mm(self) -> dict[str, list[float]]:
        return {n: (getattr(self, n) / _MM).round(9).tolist() for n in PARAM_NAMES}

    def describe(self) -> str:
        parts = []
        for n in PARAM_NAMES:
            v = getattr(self, n) / _MM
            if v.size == 1:
                parts.append(f"{n}={v[0]:g}")
            else:
                parts.append(f"{n}={v[0]:g}..{v[-1]:g} ({v.size})")
        return f"grid {self.name!r}: " + ", ".join(parts) + f"; {self.size:,} sets"

    @classmethod
    def from_ranges_mm(cls, name: str = "custom", **spec) -> Grid:
        """Build from ``name=(min, max, step)`` tuples or value lists, in millimetres."""
        missing = [n for n in PARAM_NAMES if n not in spec]
        unknown = sorted(set(spec) - set(PARAM_NAMES))
        if unknown:
            raise GridFormatError(
                f"unknown grid parameter {unknown[0]!r}; valid: {', '.join(PARAM_NAMES)}"
            )
        if missing:
            raise GridFormatError(
                f"grid is missing parameter(s) {', '.join(missing)}; all of "
                f"{', '.join(PARAM_NAMES)} are required"
            )
        return cls(**{n: _values_mm(n, spec[n]) * _MM for n in PARAM_NAMES}, name=name)


def _values_mm(name: str, spec) -> np.ndarray:
    if isinstance(spec, dict):
        keys = set(spec)
        if keys != {"min", "max", "step"}:
            raise GridFormatError(
                f"grid parameter {name}: a range needs exactly min, max, step (mm), got "
                f"{sorted(keys)}"
            )
        spec = (spec["min"], spec["max"], spec["step"])
        is_range = True
    else:
        is_range = isinstance(spec, tuple)
    if is_range:
        if len(spec) != 3:
            raise GridFormatError(f"grid parameter {name}: range must be (min, max, step)")
        lo, hi, step = (_num(name, v) for v in spec)
        if step <= 0:
            raise GridFormatError(f"grid parameter {name}: step must be positive, got {step}")
        if hi < lo:
            raise GridFormatError(f"grid parameter {name}: max {hi} is below min {lo}")
        n = int(np.floor((hi - lo) / step + 1e-9)) + 1
        if n > 100_000:
            raise GridFormatError(f"grid parameter {name}: {n} values is too many")
        return lo + step * np.arange(n)
    if isinstance(spec, list | np.ndarray):
        if len(spec) == 0:
            raise GridFormatError(f"grid parameter {name}: empty value list")
        return np.array([_num(name, v) for v in spec])
    if isinstance(spec, int | float) and not isinstance(spec, bool):
        return np.array([float(spec)])
    raise GridFormatError(
        f"grid parameter {name}: expected {{min, max, step}} or a list of values in mm, "
        f"got {spec!r}"
    )


def _num(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise GridFormatError(f"grid parameter {name}: {v!r} is not a number (mm)")
    return float(v)


#: Table 2 of the thesis, the first run (196,020 sets)
TABLE2 = Grid.from_ranges_mm(
    "table2", a=(60, 150, 10), b=(100, 300, 20), d=(10, 30, 10), r=(50, 150, 10),
    pv0=(20, 100, 10), z=(100, 600, 100),
)
#: Table 3 of the thesis, the refinement (648 sets)
TABLE3 = Grid.from_ranges_mm(
    "table3", a=(135, 145, 5), b=(130, 150, 10), d=(25, 40, 5), r=(85, 95, 5),
    pv0=(45, 55, 5), z=(100, 200, 100),
)
GRID_PRESETS = {"table2": TABLE2, "table3": TABLE3}


def load_grid(path: str | Path) -> Grid:
    """Read a grid file (``.toml`` or ``.json``, millimetres; see the module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"grid file {str(path)!r} does not exist")
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        elif path.suffix.lower() == ".toml":
            data = tomllib.loads(text)
        else:
            raise GridFormatError(f"{path}: unknown grid format {path.suffix!r}; use .toml/.json")
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise GridFormatError(f"{path}: not valid {path.suffix[1:].upper()}: {exc}") from None
    if not isinstance(data, dict):
        raise GridFormatError(f"{path}: the top level must be a table of parameters")
    name = str(data.pop("name", path.stem))
    data = {k: (v if not isinstance(v, list) else list(v)) for k, v in data.items()}
    try:
        return Grid.from_ranges_mm(name, **data)
    except GridFormatError as exc:
        raise GridFormatError(f"{path}: {exc}") from None


def resolve_grid(spec: str | Path | Grid) -> Grid:
    """A preset name (``table2``, ``table3``), a grid file path, or a :class:`Grid`."""
    if isinstance(spec, Grid):
        return spec
    if str(spec) in GRID_PRESETS:
        return GRID_PRESETS[str(spec)]
    if Path(spec).is_file():
        return load_grid(spec)
    raise GridFormatError(
        f"{str(spec)!r} is neither a grid preset ({', '.join(GRID_PRESETS)}) nor a grid file"
    )

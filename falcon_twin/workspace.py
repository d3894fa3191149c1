"""The usable workspace of a design: where the platform can go and the robot stays controllable.

A point is *usable* when (all four):

1. the inverse geometric model has a solution for every leg (eqs 9-12, ERRATA E3);
2. the solution respects every joint range of the parameters (actuated stops, knee, parallelogram);
3. it lies in front of the base, ``z > z_min`` (without joint limits the kinematic solutions
   extend symmetrically behind the base, which is no workspace);
4. it is away from parallel singularities in the working assembly mode:
   ``sign(det A_r)`` equals its sign at the home point and ``|det A_r| >= det_margin``
   (eqs 22-26).

Positions are metres in the base frame; extents are ``(min, max)`` per axis.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from falcon_twin import kinematics
from falcon_twin.params import FalconParams

__all__ = [
    "DET_MARGIN",
    "THESIS_FIG12_EXTENTS",
    "Workspace",
    "home_position",
    "usable",
    "sample",
    "extents",
]

#: default singularity margin on |det A_r| (dimensionless, rows of A_r are unit-ish vectors)
DET_MARGIN = kinematics.HOME_DET_MARGIN

#: Fig 12(b) extents quoted in section 4.4, metres: (x, y, z) -> (min, max)
THESIS_FIG12_EXTENTS = {
    "original": {"x": (-0.10, 0.10), "y": (-0.10, 0.10), "z": (0.0, 0.15)},
    "optimized": {"x": (-0.15, 0.15), "y": (-0.15, 0.15), "z": (0.0, 0.25)},
}


def home_position(params: FalconParams) -> np.ndarray:
    """A central usable point on the axis, ``(0, 0, z)``: the midpoint of the usable z range
    along the axis (:func:`falcon_twin.kinematics.default_guess`, where forward geometry
    starts). Raises ``ValueError`` when the axis has no usable point."""
    return kinematics.default_guess(params)


@functools.lru_cache(maxsize=32)
def working_mode_sign(params: FalconParams) -> float:
    """The sign of det A_r at :func:`home_position`: the working assembly mode, computed once
    per parameter set (every usable check of a robot takes it)."""
    return float(np.sign(kinematics.det_Ar(params, home_position(params))))


def usable(
    params: FalconParams,
    xyz,
    *,
    z_min: float = 0.0,
    det_margin: float = DET_MARGIN,
    mode_sign: float | None = None,
) -> np.ndarray:
    """Boolean mask ``(...)`` of usable points (see the module docstring) for ``xyz (..., 3)``."""
    xyz = np.asarray(xyz, dtype=float)
    ik = kinematics.inverse(params, xyz)
    A, _ = kinematics.constraint_matrices(params, ik)
    det = np.linalg.det(np.where(ik.reachable[..., None, None], A, np.eye(3)))
    sign = working_mode_sign(params) if mode_sign is None else mode_sign
    return (
        ik.within_limits
        & (xyz[..., 2] > z_min)
        & (np.sign(det) == sign)
        & (np.abs(det) >= det_margin)
    )


@dataclass(frozen=True)
class Workspace:
    """A sampled usable workspace: grid axes (m), the usable mask ``(nx, ny, nz)``, the
    manipulability at usable points (NaN elsewhere) and the home point."""

    params: FalconParams
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    mask: np.ndarray
    manipulability: np.ndarray
    home: np.ndarray

    @property
    def spacing(self) -> float:
        return float(self.x[1] - self.x[0])

    @property
    def volume(self) -> float:
        """Usable volume, m^3."""
        return float(self.mask.sum() * self.spacing**3)

    def extents(self) -> dict[str, tuple[float, float]]:
        """``{"x": (min, max), "y": ..., "z": ...}`` of the usable points, metres."""
        if not self.mask.any():
            raise ValueError(f"parameters {self.params.name!r} have an empty usable workspace")
        out = {}
        for axis, (name, values) in enumerate(zip("xyz", (self.x, self.y, self.z), strict=True)):
            other = tuple(i for i in range(3) if i != axis)
            hit = self.mask.any(axis=other)
            out[name] = (float(values[hit].min()), float(values[hit].max()))
        return out


def sample(
    params: FalconParams,
    *,
    spacing: float | None = None,
    z_min: float = 0.0,
    det_margin: float = DET_MARGIN,
) -> Workspace:
    """Sample the usable workspace on a regular grid (default spacing: reach / 60)."""
    reach = params.a + params.b + 2 * params.d + abs(params.r - params.c)
    h = reach / 60.0 if spacing is None else float(spacing)
    if not h > 0:
        raise ValueError(f"spacing must be positive, got {spacing!r}")
    x = np.arange(-reach, reach + h / 2, h)
    z = np.arange(z_min + h / 2, 2 * reach, h)
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    pts = np.stack([X, Y, Z], axis=-1)
    home = home_position(params)
    sign = float(np.sign(kinematics.det_Ar(params, home)))
    mask = usable(params, pts, z_min=z_min, det_margin=det_margin, mode_sign=sign)
    w = np.full(mask.shape, np.nan)
    if mask.any():
        w[mask] = kinematics.manipulability(kinematics.jacobian(params, xyz=pts[mask]))
    return Workspace(params, x, x.copy(), z, mask, w, home)


def extents(params: FalconParams, **kwargs) -> dict[str, tuple[float, float]]:
    """Usable-workspace extents of a design, metres (see :func:`sample` for the options)."""
    return sample(params, **kwargs).extents()

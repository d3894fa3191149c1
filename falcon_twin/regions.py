"""Regions of the base frame: the one shape and distance geometry of the package.

The safety layer's workspace fixture (:mod:`falcon_twin.control.safety`: the platform must stay
inside) and guidance's forbidden regions (:mod:`falcon_twin.guidance.fixtures`: the probe must
stay out) are the same shapes, defined here once. Positions are metres in the base frame.

- :class:`Sphere`: ``|x - center| <= radius``; ``s(x) = |x - center| - radius``.
- :class:`Box`: ``low <= x <= high``, axis-aligned; ``s(x)`` outside the distance to the box,
  inside minus the distance to the nearest face.
- :class:`HalfSpace`: ``(x - point) . normal_out <= 0``; ``s(x) = (x - point) . normal_out``.

Each set is closed and ``s(x)``, the signed distance, is negative inside. Every region has
:meth:`Region.signed_distance` and :meth:`Region.normal` (unit, out of the region: the
gradient of ``s``) for one point ``(3,)``, the per-period calls of the force laws, and
:meth:`Region.contains` (the surface belongs to the region) for points ``(..., 3)``. The bounded
regions (:class:`Sphere`, :class:`Box`, the shapes a safety fixture may take) add
:meth:`~Sphere.project` (the nearest point of the region), :meth:`~Sphere.distance_outside`,
:meth:`~Sphere.outward_normals` (of the faces a point touches) and
:meth:`~Sphere.surface_samples` (points on the surface, to check a fixture against the
workspace).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Region", "Sphere", "Box", "HalfSpace", "norm", "finite_point"]


def norm(v: np.ndarray) -> float:
    """Euclidean norm of a float vector ``(n,)``: ``numpy.linalg.norm``'s own
    ``sqrt(v . v)``, the same number without its per-call overhead (the laws run each period)."""
    return math.sqrt(v.dot(v))


def finite_point(name: str, value) -> np.ndarray:
    """``value`` as a float point (3,) m; ``ValueError`` naming ``name`` unless it is three
    finite numbers."""
    p = np.asarray(value, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite point of shape (3,), got {value!r}")
    return p


class Region(abc.ABC):
    """A closed region of the base frame (module docstring)."""

    @abc.abstractmethod
    def signed_distance(self, x: np.ndarray) -> float:
        """m from the point ``x`` (3,) to the region's surface; negative inside."""

    @abc.abstractmethod
    def normal(self, x: np.ndarray) -> np.ndarray:
        """Unit vector (3,) at ``x`` pointing out of the region (the gradient of
        :meth:`signed_distance`)."""

    @abc.abstractmethod
    def contains(self, x) -> np.ndarray:
        """Whether the points ``x`` (..., 3) lie in the region, surface included, ``(...)``."""


@dataclass(frozen=True)
class Sphere(Region):
    """Ball ``|x - center| <= radius`` (m)."""

    center: np.ndarray
    radius: float

    def __post_init__(self):
        object.__setattr__(self, "center", finite_point("sphere center", self.center))
        r = float(self.radius)
        if not (math.isfinite(r) and r > 0):
            raise ValueError(f"sphere radius must be positive, got {self.radius!r}")
        object.__setattr__(self, "radius", r)

    def signed_distance(self, x):
        return float(norm(x - self.center) - self.radius)

    def normal(self, x):
        d = x - self.center
        n = float(norm(d))
        return d / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])

    def contains(self, x) -> np.ndarray:
        return np.linalg.norm(np.asarray(x, dtype=float) - self.center, axis=-1) <= self.radius

    def project(self, x) -> np.ndarray:
        """The nearest point of the ball to each of ``x`` (..., 3): itself when inside, else on
        the surface (to rounding: :meth:`contains` may say False by 1e-18 m)."""
        d = np.asarray(x, dtype=float) - self.center
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        scale = np.minimum(1.0, self.radius / np.maximum(n, 1e-300))
        return self.center + d * scale

    def distance_outside(self, x) -> np.ndarray:
        """m from ``x`` (..., 3) to the ball, 0 inside."""
        d = np.linalg.norm(np.asarray(x, dtype=float) - self.center, axis=-1)
        return np.maximum(d - self.radius, 0.0)

    def outward_normals(self, x, tol: float = 0.0) -> np.ndarray:
        """The outward normal ``(1, 3)`` where ``x`` is on the surface (within ``tol``) or
        beyond, else ``(0, 3)``."""
        d = np.asarray(x, dtype=float) - self.center
        n = np.linalg.norm(d)
        if n < self.radius - tol or n == 0:
            return np.zeros((0, 3))
        return (d / n)[None]

    def surface_samples(self, n: int = 12) -> np.ndarray:
        """Points ``(2 n^2, 3)`` on the sphere, ``n`` polar by ``2 n`` azimuthal angles."""
        u = np.linspace(0, np.pi, n)
        v = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
        U, V = np.meshgrid(u, v, indexing="ij")
        dirs = np.stack([np.sin(U) * np.cos(V), np.sin(U) * np.sin(V), np.cos(U)], -1)
        return self.center + self.radius * dirs.reshape(-1, 3)


@dataclass(frozen=True)
class Box(Region):
    """Axis-aligned box ``low <= x <= high`` (m)."""

    low: np.ndarray
    high: np.ndarray

    def __post_init__(self):
        lo, hi = finite_point("box low", self.low), finite_point("box high", self.high)
        if np.any(lo >= hi):
            raise ValueError(f"box must have low < high on every axis, got low {lo.tolist()}, "
                             f"high {hi.tolist()}")
        object.__setattr__(self, "low", lo)
        object.__setattr__(self, "high", hi)

    def signed_distance(self, x):
        q = np.maximum(self.low - x, x - self.high)  # per-axis distance outside (> 0) / inside
        outside = norm(np.maximum(q, 0.0))
        return float(outside if outside > 0 else q.max())

    def normal(self, x):
        q = np.maximum(self.low - x, x - self.high)
        if np.any(q > 0):
            d = x - np.clip(x, self.low, self.high)
            return d / norm(d)
        axis = int(np.argmax(q))  # nearest face from inside
        n = np.zeros(3)
        n[axis] = 1.0 if (x[axis] - self.high[axis]) >= (self.low[axis] - x[axis]) else -1.0
        return n

    def contains(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.all((x >= self.low) & (x <= self.high), axis=-1)

    def project(self, x) -> np.ndarray:
        """The nearest point of the box to each of ``x`` (..., 3): itself when inside."""
        return np.clip(np.asarray(x, dtype=float), self.low, self.high)

    def distance_outside(self, x) -> np.ndarray:
        """m from ``x`` (..., 3) to the box, 0 inside."""
        x = np.asarray(x, dtype=float)
        return np.linalg.norm(x - self.project(x), axis=-1)

    def outward_normals(self, x, tol: float = 0.0) -> np.ndarray:
        """Unit outward normals ``(k, 3)`` of the faces ``x`` touches or lies beyond."""
        x = np.asarray(x, dtype=float)
        rows = []
        for axis in range(3):
            if x[axis] >= self.high[axis] - tol:
                rows.append(np.eye(3)[axis])
            if x[axis] <= self.low[axis] + tol:
                rows.append(-np.eye(3)[axis])
        return np.array(rows).reshape(-1, 3)

    def surface_samples(self, n: int = 7) -> np.ndarray:
        """Points ``(6 n^2, 3)`` on the faces, an ``n`` by ``n`` grid on each."""
        g = np.linspace(0.0, 1.0, n)
        U, V = np.meshgrid(g, g, indexing="ij")
        pts = []
        for axis in range(3):
            others = [i for i in range(3) if i != axis]
            for side in (self.low[axis], self.high[axis]):
                p = np.empty((U.size, 3))
                p[:, axis] = side
                p[:, others[0]] = self.low[others[0]] + U.ravel() * np.ptp(
                    [self.low[others[0]], self.high[others[0]]])
                p[:, others[1]] = self.low[others[1]] + V.ravel() * np.ptp(
                    [self.low[others[1]], self.high[others[1]]])
                pts.append(p)
        return np.concatenate(pts)


@dataclass(frozen=True)
class HalfSpace(Region):
    """Half-space ``(x - point) . normal_out <= 0``: everything on the far side of the plane
    through ``point`` from ``normal_out`` (unit after normalisation)."""

    point: np.ndarray
    normal_out: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "point", finite_point("half-space point", self.point))
        n = finite_point("half-space normal", self.normal_out)
        length = norm(n)
        if length < 1e-12:
            raise ValueError(f"half-space normal must be non-zero, got {n.tolist()}")
        object.__setattr__(self, "normal_out", n / length)

    def signed_distance(self, x):
        return float((x - self.point) @ self.normal_out)

    def normal(self, x):
        return self.normal_out.copy()

    def contains(self, x) -> np.ndarray:
        return (np.asarray(x, dtype=float) - self.point) @ self.normal_out <= 0.0

"""Unit quaternions ``q = [eta, eps_x, eps_y, eps_z]`` (scalar first, thesis section 2.1).

A quaternion ``q`` maps vectors from the probe (marker) frame into the tracker frame:
``v_tracker = R(q) v_probe``; the columns of ``R(q)`` are the probe axes in tracker coordinates.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["QuaternionError", "normalize", "to_matrix", "from_matrix", "mean_quaternion"]


class QuaternionError(ValueError):
    """A quaternion array is malformed (shape, NaN, zero norm)."""


def _as_quats(q, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] != 4:
        raise QuaternionError(f"{name} must have shape (..., 4) [eta, eps_x, eps_y, eps_z], "
                              f"got {q.shape}")
    bad = ~np.all(np.isfinite(q), axis=-1)
    if np.any(bad):
        idx = np.argwhere(bad)[0].tolist()
        raise QuaternionError(f"{name} has a non-finite entry at index {idx}: {q[tuple(idx)]}")
    return q


def normalize(q) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion raises :class:`QuaternionError`."""
    q = _as_quats(q)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n == 0):
        raise QuaternionError("q holds a zero quaternion, which is no rotation")
    return q / n


def to_matrix(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (scalar first)."""
    q = normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def from_matrix(R) -> np.ndarray:
    """Unit quaternions ``(..., 4)``, scalar first with ``eta >= 0``, of rotation matrices."""
    R = np.asarray(R, dtype=float)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def mean_quaternion(q, *, max_iter: int = 20) -> np.ndarray:
    """Mean orientation of eq 4 with the ``q ~ -q`` ambiguity handled, ``(4,)``, ``eta >= 0``.

    Eq 4 (the normalised arithmetic mean) minimises the summed squared chordal distance of
    eq 3 only when all quaternions lie in one hemisphere: ``q`` and ``-q`` are the same
    rotation, and a tracker may report either. Each quaternion is therefore given the sign
    that makes it closest to the mean, starting from the principal eigenvector of
    ``sum q q^T`` (sign-free), and eq 4 is repeated until no sign changes.

    Parameters
    ----------
    q : array ``(N, 4)`` of quaternions ``[eta, eps_x, eps_y, eps_z]`` (normalised here).
    """
    q = normalize(q)
    if q.ndim != 2 or len(q) == 0:
        raise QuaternionError(f"q must have shape (N, 4) with N >= 1, got {q.shape}")
    _, vecs = np.linalg.eigh(q.T @ q)
    ref = vecs[:, -1]
    signs = np.where(q @ ref < 0, -1.0, 1.0)
    for _ in range(max_iter):
        s = (signs[:, None] * q).sum(axis=0)
        norm = np.linalg.norm(s)
        if norm == 0:
            raise QuaternionError("the quaternions cancel out: no mean orientation (eq 4)")
        mean = s / norm  # eq 4
        new = np.where(q @ mean < 0, -1.0, 1.0)
        if np.array_equal(new, signs):
            break
        signs = new
    return -mean if mean[0] < 0 else mean

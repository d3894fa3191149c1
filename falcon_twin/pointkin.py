"""Single-point kinematics for the control loop: the same equations as
:mod:`falcon_twin.kinematics`, written with scalar ``math`` so one call costs microseconds
instead of the batch code's numpy overhead (about 1 ms for one point). Tested against
:mod:`falcon_twin.kinematics`, the reference implementation.

* :meth:`PointKinematics.inverse`: IGM of one point (eqs 8-13, ERRATA E1-E3 closed form) with
  ``A_r`` and ``B`` (eqs 22-27, ERRATA E5).
* :meth:`PointKinematics.track`: forward geometry by Newton's method (ERRATA, forward
  geometry) warm-started at the previous solution; between two control periods the platform
  moves micrometres, so one or two iterations reach 1e-12 rad. It holds the assembly mode (sign
  of ``det A_r``) and reports failure instead of jumping to another solution.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from falcon_twin.dynamics import GRAVITY
from falcon_twin.kinematics import wrap_angle_scalar
from falcon_twin.params import FalconParams

__all__ = ["PointKinematics", "PointIK"]


class PointIK(NamedTuple):
    """IGM of one point: angles as lists of 3 floats (rad), ``A`` rows, ``B`` diagonal."""

    theta1: list
    theta2: list
    theta3: list
    A: list
    B: list


class PointKinematics:
    """Scalar kinematics of one robot; see the module docstring."""

    def __init__(self, params: FalconParams) -> None:
        self.params = params
        self._legs = [(math.cos(p), math.sin(p)) for p in params.phi]

    def inverse(self, xyz) -> PointIK | None:
        """:class:`PointIK` at one point, or None where a leg cannot close (arccos arguments
        outside [-1, 1], ERRATA E3)."""
        pr = self.params
        x, y, z = float(xyz[0]), float(xyz[1]), float(xyz[2])
        th1 = [0.0, 0.0, 0.0]
        th2 = [0.0, 0.0, 0.0]
        th3s = [0.0, 0.0, 0.0]
        B = [0.0, 0.0, 0.0]
        A = [[0.0] * 3 for _ in range(3)]
        for i, (cp, sp) in enumerate(self._legs):
            pu = cp * x + sp * y - pr.r  # eq 8
            pv = -sp * x + cp * y + pr.pv0  # eq 8
            arg3 = (pv - pr.s) / pr.b  # eq 9
            if not -1.0 <= arg3 <= 1.0:
                return None
            th3 = math.acos(arg3)
            s3, c3 = math.sin(th3), arg3
            K = 2.0 * pr.d + pr.b * s3
            X = pu + pr.c
            rho = math.hypot(X, z)
            if rho == 0.0:
                return None
            arg1 = (rho * rho + pr.a * pr.a - K * K) / (2.0 * pr.a * rho)  # ERRATA E3
            if not -1.0 <= arg1 <= 1.0:
                return None
            t1 = wrap_angle_scalar(math.atan2(z, X) - math.acos(arg1))  # ERRATA E3, wrapped
            t2 = math.atan2(z - pr.a * math.sin(t1), X - pr.a * math.cos(t1))  # eq 13, E2
            s2, c2 = math.sin(t2), math.cos(t2)
            A[i][0] = c2 * s3 * cp - c3 * sp  # eq 24
            A[i][1] = c2 * s3 * sp + c3 * cp  # eq 25
            A[i][2] = s2 * s3  # eq 26
            B[i] = pr.a * math.sin(t2 - t1) * s3  # eq 27
            th1[i], th2[i], th3s[i] = t1, t2, th3
        return PointIK(th1, th2, th3s, A, B)

    def within_limits(self, ik: PointIK) -> bool:
        """Every joint inside its range (the parameters' theta1, theta2 - theta1, theta3)."""
        pr = self.params
        for i in range(3):
            rel = wrap_angle_scalar(ik.theta2[i] - ik.theta1[i])
            if not (pr.theta1_range[0] <= ik.theta1[i] <= pr.theta1_range[1]
                    and pr.theta2_rel_range[0] <= rel <= pr.theta2_rel_range[1]
                    and pr.theta3_range[0] <= ik.theta3[i] <= pr.theta3_range[1]):
                return False
        return True

    @staticmethod
    def _det(A) -> float:
        return (A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1])
                - A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0])
                + A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0]))

    @classmethod
    def _inv(cls, A):
        det = cls._det(A)
        if det == 0.0:
            return None, 0.0
        inv = [[0.0] * 3 for _ in range(3)]
        for r in range(3):
            for c in range(3):
                r1, r2 = [k for k in range(3) if k != c]
                c1, c2 = [k for k in range(3) if k != r]
                cof = A[r1][c1] * A[r2][c2] - A[r1][c2] * A[r2][c1]
                inv[r][c] = (-1) ** (r + c) * cof / det
        return inv, det

    def jacobian(self, xyz) -> np.ndarray | None:
        """``J = A_r^-1 B`` (eq 21, ERRATA E5), ``(3, 3)`` m/rad, or None if unreachable."""
        res = self.inverse(xyz)
        if res is None:
            return None
        inv, _ = self._inv(res.A)
        B = res.B
        if inv is None:
            return None
        return np.array([[inv[r][c] * B[c] for c in range(3)] for r in range(3)])

    def gravity(self, xyz, gravity=GRAVITY) -> np.ndarray | None:
        """Gravity torques ``G`` (3,) N m (eq 42 with ERRATA) for the gravity vector ``gravity``
        (3,) m/s^2 of the base frame, as :func:`falcon_twin.dynamics.gravity` takes it; None if
        unreachable. For the default ``(0, 0, -g)``:
        ``a g (m_a/2 + m_b) cos th1_i + m_p g (J^T e_z)_i``."""
        ik = self.inverse(xyz)
        if ik is None:
            return None
        inv, _ = self._inv(ik.A)
        if inv is None:
            return None
        pr = self.params
        gx, gy, gz = float(gravity[0]), float(gravity[1]), float(gravity[2])
        crank_z = pr.a * -gz * (0.5 * pr.m_a + pr.m_b)  # eq 42, first term, along -z
        crank_xy = pr.a * (0.5 * pr.m_a + pr.m_b)  # eq 42, first term, in the base plane
        out = []
        for i, (cp, sp) in enumerate(self._legs):
            t1 = ik.theta1[i]
            # crank tip moves on R(phi)^T (-sin th1, 0, cos th1) (eqs 5, 7, 8); the terms in gx, gy
            # are exactly zero for the default gravity, so its torques are those of -z alone
            g_crank = crank_z * math.cos(t1) + crank_xy * math.sin(t1) * (cp * gx + sp * gy)
            # -m_p (J^T gravity)_i with J[r][i] = inv[r][i] B_i (eq 21)
            g_plat = (pr.m_p * -gz * inv[2][i] * ik.B[i]
                      - pr.m_p * (gx * inv[0][i] + gy * inv[1][i]) * ik.B[i])
            out.append(g_crank + g_plat)  # eq 42
        return np.array(out)

    def track(self, theta1, guess, *, tol: float = 1e-12, max_iter: int = 8):
        """Forward geometry from ``guess``: ``(xyz (3,), J (3, 3))`` or None when Newton
        fails, leaves the reachable set or changes the sign of ``det A_r``."""
        target = [float(v) for v in theta1]
        x = [float(v) for v in guess]
        res = self.inverse(x)
        if res is None:
            return None
        th, A, B = res.theta1, res.A, res.B
        inv, det0 = self._inv(A)
        if inv is None:
            return None
        for _ in range(max_iter):
            d = [wrap_angle_scalar(target[i] - th[i]) for i in range(3)]
            if max(abs(v) for v in d) < tol:
                break
            step = [sum(inv[r][c] * B[c] * d[c] for c in range(3)) for r in range(3)]  # eq 21
            x = [x[k] + step[k] for k in range(3)]
            res = self.inverse(x)
            if res is None:
                return None
            th, A, B = res.theta1, res.A, res.B
            inv, det = self._inv(A)
            if inv is None or det * det0 <= 0.0:
                return None
        else:
            d = [wrap_angle_scalar(target[i] - th[i]) for i in range(3)]
            if max(abs(v) for v in d) >= max(tol, 1e-9):
                return None
        J = np.array([[inv[r][c] * B[c] for c in range(3)] for r in range(3)])
        return np.array(x), J

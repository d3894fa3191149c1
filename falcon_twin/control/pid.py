"""A discrete PID controller, vectorised over channels (one per motor).

The form is the textbook one of Astrom and Hagglund, *Advanced PID Control* (2006), ch. 3,
discretised with the sampling period ``dt``:

.. math::

    u_k = K_p (b\\,r_k - y_k) + I_k + D_k + u_{ff}

* **P** with setpoint weight ``b`` (1 by default: plain error).
* **I** is stored already multiplied by ``K_i`` (``I_{k+1} = I_k + K_i\\,dt\\,e_k``, forward
  Euler), so a change of ``K_i`` never makes the output jump.
* **D** acts on the measurement (no derivative kick on setpoint steps) through a first-order
  filter of time constant ``T_f`` (backward Euler):
  ``D_k = T_f/(T_f+dt) D_{k-1} - K_d/(T_f+dt) (y_k - y_{k-1})``. With ``derivative_on="error"``
  it acts on ``e = r - y`` instead (useful when the reference is smooth and its lead matters).
* **Output limits** clip ``u``; **anti-windup** by *clamping* (the integrator stops when the
  output is saturated and the error would push it further) or by *back-calculation*
  (``I += K_t dt (u_sat - u)``, tracking gain ``K_t``, default ``1/T_t`` with
  ``T_t = sqrt(T_i T_d)`` or ``T_i`` for a PI).
* **Bumpless gain changes**: :meth:`PID.set_gains` rewrites the integrator so that the output
  computed from the last inputs is unchanged.

Every gain and limit is a scalar or an array broadcastable to ``(n,)``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

__all__ = ["PID"]

AntiWindup = Literal["clamp", "backcalc", "none"]
_ANTI_WINDUP = ("clamp", "backcalc", "none")


def _vector(
    name: str, value, n: int, *, nonnegative: bool = True, allow_inf: bool = False
) -> np.ndarray:
    try:
        v = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    except ValueError:
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {value!r}") from None
    if np.any(np.isnan(v)) or (not allow_inf and not np.all(np.isfinite(v))):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if nonnegative and np.any(v < 0):
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return v


def _state_row(k: int, doc: str) -> property:
    """A property reading (as a copy) and writing row ``k`` of :attr:`PID._state`."""

    def get(self) -> np.ndarray:
        return self._state[k].copy()

    def put(self, value) -> None:
        self._state[k] = value

    return property(get, put, doc=doc)


class PID:
    """Discrete PID over ``n`` independent channels.

    Parameters
    ----------
    kp, ki, kd : gains, scalar or ``(n,)``; ``ki`` per second, ``kd`` in seconds times ``kp``'s
        unit.
    dt : sampling period, s.
    n : number of channels (3 for the three motors).
    derivative_filter : time constant ``T_f`` of the derivative filter, s (default ``dt``:
        a light filter; 0 gives the raw backward difference).
    output_limits : ``(low, high)``, each scalar or ``(n,)``; default unbounded.
    anti_windup : ``"clamp"`` (conditional integration), ``"backcalc"`` or ``"none"``.
    tracking_gain : back-calculation gain ``K_t``, 1/s (default ``1/T_t`` as in the module
        docstring).
    setpoint_weight : ``b`` of the proportional term.
    derivative_on : ``"measurement"`` (default) or ``"error"``.
    """

    def __init__(
        self,
        kp,
        ki=0.0,
        kd=0.0,
        *,
        dt: float,
        n: int = 3,
        derivative_filter: float | None = None,
        output_limits=(-np.inf, np.inf),
        anti_windup: AntiWindup = "clamp",
        tracking_gain=None,
        setpoint_weight=1.0,
        derivative_on: Literal["measurement", "error"] = "measurement",
    ) -> None:
        if not (isinstance(n, int | np.integer) and n >= 1):
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be positive, got {dt!r}")
        if anti_windup not in _ANTI_WINDUP:
            raise ValueError(
                f"anti_windup must be one of {', '.join(_ANTI_WINDUP)}, got {anti_windup!r}"
            )
        if derivative_on not in ("measurement", "error"):
            raise ValueError(
                f"derivative_on must be 'measurement' or 'error', got {derivative_on!r}"
            )
        self.n = int(n)
        self.dt = float(dt)
        tf = self.dt if derivative_filter is None else derivative_filter
        self.derivative_filter = float(_vector("derivative_filter", tf, 1)[0])
        self.anti_windup = anti_windup
        self.derivative_on = derivative_on
        self.setpoint_weight = _vector("setpoint_weight", setpoint_weight, self.n)
        lo, hi = output_limits
        self.low = _vector("output_limits[0]", lo, self.n, nonnegative=False, allow_inf=True)
        self.high = _vector("output_limits[1]", hi, self.n, nonnegative=False, allow_inf=True)
        if np.any(self.low >= self.high):
            raise ValueError(f"output_limits must have low < high, got {output_limits!r}")
        self.kp = _vector("kp", kp, self.n)
        self.ki = _vector("ki", ki, self.n)
        self.kd = _vector("kd", kd, self.n)
        self._tracking_gain = tracking_gain
        self.tracking_gain = self._default_tracking_gain(tracking_gain)
        #: counts the gain changes (:meth:`set_gains`), for holders of :meth:`packed`
        self.version = 0
        self.reset()

    # -- state ----------------------------------------------------------------------------
    #: rows of the packed state ``_state`` (8, n), shared with the compiled
    #: :func:`falcon_twin.control.kernels.pid_update`
    _ROWS = ("integral", "derivative", "last_signal", "last_error", "last_p_error", "output",
             "saturated", "has_last")

    def reset(self, integral=0.0) -> None:
        """Forget the past: integrator set to ``integral`` (output units), derivative to 0."""
        self._state = np.zeros((len(self._ROWS), self.n))
        self._state[0] = _vector("integral", integral, self.n, nonnegative=False)

    integral = _state_row(0, "The integrator, ``(n,)``, in output units.")
    derivative = _state_row(1, "The filtered derivative term, ``(n,)``.")
    _last_error = _state_row(3, "``e`` of the last update.")
    _last_p_error = _state_row(4, "``b r - y`` of the last update.")
    output = _state_row(5, "The last output, after limits, ``(n,)``.")

    @property
    def saturated(self) -> np.ndarray:
        """Channels whose last output was clipped, ``(n,)`` bool."""
        return self._state[6] != 0.0

    @property
    def _last_signal(self) -> np.ndarray | None:
        """y (or e) of the previous update; None before the first."""
        return self._state[2].copy() if self._state[7, 0] else None

    def _default_tracking_gain(self, tracking_gain) -> np.ndarray:
        if tracking_gain is not None:
            return _vector("tracking_gain", tracking_gain, self.n)
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = np.where(self.ki > 0, self.kp / self.ki, np.inf)
            td = np.where(self.kp > 0, self.kd / self.kp, 0.0)
            tt = np.where(td > 0, np.sqrt(ti * td), ti)  # Astrom-Hagglund rule T_t = sqrt(Ti Td)
            return np.where(np.isfinite(tt) & (tt > 0), 1.0 / tt, 1.0 / self.dt)

    # -- the update -------------------------------------------------------------------------
    def update(self, setpoint, measurement, feedforward=0.0) -> np.ndarray:
        """One sampling period: returns the limited output ``(n,)`` and advances the state."""
        r = self._input("setpoint", setpoint)
        y = self._input("measurement", measurement)
        ff = self._input("feedforward", feedforward)
        e = r - y
        p_err = self.setpoint_weight * r - y
        signal = -y if self.derivative_on == "measurement" else e
        st = self._state
        if st[7, 0]:
            tf, dt = self.derivative_filter, self.dt
            st[1] = (tf * st[1] + self.kd * (signal - st[2])) / (
                tf + dt
            )  # backward-Euler filtered derivative, Astrom-Hagglund eq 3.25
        st[2] = signal
        u = self.kp * p_err + st[0] + st[1] + ff
        u_sat = np.clip(u, self.low, self.high)
        st[6] = u_sat != u
        step = self.ki * self.dt * e  # forward-Euler integral
        if self.anti_windup == "clamp":
            # Conditional integration: freeze where the output is saturated and the error
            # would drive it deeper into saturation.
            pushing = ((u > self.high) & (e > 0)) | ((u < self.low) & (e < 0))
            st[0] = st[0] + np.where(pushing, 0.0, step)
        elif self.anti_windup == "backcalc":
            st[0] = st[0] + step + self.tracking_gain * self.dt * (u_sat - u)
        else:
            st[0] = st[0] + step
        st[3] = e
        st[4] = p_err
        st[5] = u_sat
        st[7] = 1.0
        return u_sat.copy()

    def _input(self, name: str, value) -> np.ndarray:
        v = np.asarray(value, dtype=float)
        if v.shape != (self.n,):
            return _vector(name, value, self.n, nonnegative=False)
        if not np.isfinite(v).all():
            raise ValueError(f"{name} must be finite, got {value!r}")
        return v

    # -- gains ------------------------------------------------------------------------------
    def set_gains(self, kp=None, ki=None, kd=None, *, tracking_gain=None) -> None:
        """Change gains without a bump: the integrator absorbs the change of the P and D terms
        so that the output computed from the last inputs stays the same."""
        kp_new = self.kp if kp is None else _vector("kp", kp, self.n)
        ki_new = self.ki if ki is None else _vector("ki", ki, self.n)
        kd_new = self.kd if kd is None else _vector("kd", kd, self.n)
        # D state scales with kd; the lost or gained part goes into the integrator.
        with np.errstate(divide="ignore", invalid="ignore"):
            d_new = np.where(self.kd > 0, self.derivative * kd_new / self.kd, 0.0)
        self.integral = (
            self.integral
            + (self.kp - kp_new) * self._last_p_error
            + (self.derivative - d_new)
        )
        self.derivative = d_new
        self.kp, self.ki, self.kd = kp_new, ki_new, kd_new
        self.version += 1  # packed() is out of date
        if tracking_gain is not None:
            self._tracking_gain = tracking_gain
        self.tracking_gain = self._default_tracking_gain(self._tracking_gain)

    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """Constants of the compiled :func:`falcon_twin.control.kernels.pid_update`: ``gains``
        ``(7, n)`` (kp, ki, kd, setpoint weight, low, high, tracking gain) and ``modes``
        (derivative filter, dt, anti-windup code, derivative-on code); rebuilt after
        :meth:`set_gains`."""
        gains = np.stack([self.kp, self.ki, self.kd, self.setpoint_weight, self.low, self.high,
                          self.tracking_gain])
        modes = np.array([self.derivative_filter, self.dt,
                          _ANTI_WINDUP.index(self.anti_windup),
                          ("measurement", "error").index(self.derivative_on)], dtype=float)
        return gains, modes

    def unlimited_output(self) -> np.ndarray:
        """``K_p e + I + D`` from the last inputs with the current gains, before limits and
        without feed-forward (what :meth:`set_gains` keeps constant)."""
        return self.kp * self._last_p_error + self.integral + self.derivative

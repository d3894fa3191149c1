"""The one delay estimator of the project: how far one sampled signal trails another.

Used by :func:`falcon_twin.twin.compare.compare` (a run log against another) and by the ellipse
experiment's lag of the actual path behind the reference
(:func:`falcon_twin.experiments.ellipse.tracking_metrics`).

The core, :func:`correlation_curve`, is a normalised (Pearson) cross-correlation: a window of
``b`` against every equally long window of ``a`` within ``+-k`` samples, each window's mean
removed and its correlation divided by both windows' norms. Every lag compares full windows
(no bias toward zero lag), an offset between the signals (a sag under gravity, an encoder
zero) does not count, and the peak is the delay even over a fraction of a period.
:func:`peak` refines the best lag below one sample by a parabola through the peak and its two
neighbours.

:func:`estimate_delay` makes that robust on whole runs whose parts behave differently (a
lead-in that one controller follows with a transient the other does not have, then a steady
part): it restricts the search to the overlap of motion and to the columns that move in both
signals, estimates on the positions over that whole overlap, and checks the result against the
run's parts and against the velocities. The result carries its confidence (the share of the
parts that agree), the peak correlation, and warnings in words.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

__all__ = ["DelayEstimate", "correlation_curve", "peak", "delay_in_window", "estimate_delay"]


def _columns(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def correlation_curve(a, b, k: int) -> np.ndarray:
    """Pearson correlation ``(2 k + 1,)`` of ``b`` (``(n,)`` or ``(n, c)``) with the windows
    ``a[j : j + n]`` of ``a`` (``(n + 2 k,)`` or ``(n + 2 k, c)``), ``j = 0 .. 2 k``; columns
    are pooled (summed covariances over the summed variances). Index ``j`` is a delay of
    ``k - j`` samples of ``b`` behind ``a``: ``b[i] ~ a[i + k - delay]``."""
    a, b = _columns(a), _columns(b)
    n = len(b)
    if a.shape[1] != b.shape[1] or len(a) != n + 2 * k or k < 0 or n < 2:
        raise ValueError(f"a must have {n} + 2 k samples of b's {b.shape[1]} columns; got a "
                         f"{a.shape}, b {b.shape}, k {k}")
    b = b - b.mean(axis=0)
    cov = np.zeros(2 * k + 1)
    var_a = np.zeros(2 * k + 1)
    for c in range(a.shape[1]):
        col = a[:, c]
        # sum_i a[i + j] b[i]; b has zero mean, so the window means of a drop out
        cov += signal.correlate(col, b[:, c], mode="valid")
        c1 = np.concatenate([[0.0], np.cumsum(col)])
        c2 = np.concatenate([[0.0], np.cumsum(col * col)])
        s1 = c1[n:] - c1[:-n]
        var_a += np.maximum(c2[n:] - c2[:-n] - s1 * s1 / n, 0.0)
    var_b = float(np.sum(b * b))
    return cov / np.sqrt(np.maximum(var_a * var_b, 1e-300))


def peak(curve, k: int) -> tuple[float, float]:
    """``(delay in samples, peak value)`` of a :func:`correlation_curve`, the delay refined
    below one sample by the vertex of the parabola through the peak and its neighbours."""
    curve = np.asarray(curve, dtype=float)
    j = int(np.argmax(curve))
    shift = 0.0
    if 0 < j < len(curve) - 1:
        y0, y1, y2 = curve[j - 1], curve[j], curve[j + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            shift = 0.5 * (y0 - y2) / den
    return float(k - j - shift), float(curve[j])


def delay_in_window(a, b, dt: float) -> tuple[float, float]:
    """Delay (s, positive when ``b`` trails ``a``) and peak correlation of ``b`` (``n``
    samples) against ``a`` sampled on the same grid but extended by ``k`` samples on both
    sides (``n + 2 k`` samples), so that every lag in ``[-k, k]`` compares full windows."""
    a, b = _columns(a), _columns(b)
    extra = len(a) - len(b)
    if extra < 2 or extra % 2:
        raise ValueError(f"a must be longer than b by an even number of samples, got {len(a)} "
                         f"and {len(b)}")
    k = extra // 2
    d, value = peak(correlation_curve(a, b, k), k)
    return d * dt, value


@dataclass
class DelayEstimate:
    """What :func:`estimate_delay` found (s); ``confidence`` in [0, 1]."""

    delay: float  # s, b behind a (positions, the whole overlap of motion)
    confidence: float  # share of the run's parts within ``tolerance`` of ``delay``
    peak_correlation: float  # of the positions, at the delay
    velocity_delay: float  # s, the same on the velocities (the check)
    tolerance: float  # s, what "agree" means
    windows: list[float] = field(default_factory=list)  # s, per part of the run (positions)
    velocity_windows: list[float] = field(default_factory=list)  # s, per part (velocities)
    window_length: float = 0.0  # s
    warnings: list[str] = field(default_factory=list)
    columns: list[int] = field(default_factory=list)  # the columns the estimate used
    motion: tuple[float, float] = (0.0, 0.0)  # s from b's first sample: overlap of motion

    def to_dict(self) -> dict:
        return {"delay_s": self.delay, "confidence": self.confidence,
                "peak_correlation": self.peak_correlation,
                "velocity_delay_s": self.velocity_delay, "tolerance_s": self.tolerance,
                "window_delays_s": self.windows, "velocity_window_delays_s":
                self.velocity_windows, "window_length_s": self.window_length,
                "columns": list(self.columns), "motion_s": list(self.motion),
                "warnings": list(self.warnings)}


def _smooth(x: np.ndarray, width: int) -> np.ndarray:
    """Moving average over ``width`` samples (edges: the shorter window), per column."""
    if width <= 1:
        return x
    kernel = np.ones(width)
    num = np.stack([np.convolve(x[:, c], kernel, mode="same") for c in range(x.shape[1])], -1)
    den = np.convolve(np.ones(len(x)), kernel, mode="same")[:, None]
    return num / den


def _pooled(a, b, m: int, lo: int, hi: int, cols) -> tuple[float, float]:
    """Delay (samples) and peak of the columns ``cols`` pooled, ``b[lo:hi]`` against ``a``."""
    return peak(correlation_curve(a[lo - m:hi + m][:, cols], b[lo:hi][:, cols], m), m)


def estimate_delay(a, b, dt: float, *, max_delay: float, windows: int = 3,
                   motion_fraction: float = 0.05, min_correlation: float = 0.9,
                   min_range: float = 0.1, velocity_smoothing: float = 0.01) -> DelayEstimate:
    """Delay of ``b`` behind ``a`` (``b(t) ~ a(t - delay)``), both ``(n,)`` or ``(n, c)`` on
    the same uniform grid of step ``dt`` (s), searched within ``+-max_delay`` (s).

    1. The overlap of motion: from the first to the last sample where both signals move
       (smoothed speed above ``motion_fraction`` of its 95th percentile), at least
       ``m = ceil(max_delay / dt)`` samples in from both ends so every lag compares full
       windows. Rest before and after a run carries no timing.
    2. The columns that move together: a column whose range is below ``min_range`` of the
       largest column's, or whose own correlation peak is below ``min_correlation`` (one log
       moves on it, the other not, such as a sag under gravity one controller has and the other
       not), is left out; the best column is kept if none qualifies.
    3. The delay: the peak of the retained columns' pooled correlation over the whole overlap
       of motion (positions: long windows keep the estimate well conditioned; over a short
       window a ramp shifted in time and a ramp offset look alike).
    4. Its confidence: the overlap cut into ``windows`` parts (each at least ``4 max_delay``),
       the share of parts whose own delay lies within ``tolerance = max(2 dt, 10 % of
       |delay|)``; a lead-in that one signal follows differently shows here. The velocities
       (positions smoothed over ``velocity_smoothing`` s, differentiated) give the check
       ``velocity_delay``. Disagreements become ``warnings``.
    """
    a, b = _columns(a), _columns(b)
    if a.shape != b.shape:
        raise ValueError(f"a and b must have the same shape, got {a.shape} and {b.shape}")
    if not max_delay > 0:
        raise ValueError(f"max_delay must be positive, got {max_delay!r}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt!r}")
    m = int(np.ceil(max_delay / dt))
    n = len(a)
    if n - 2 * m < 4:
        raise ValueError(f"the signals overlap for {n * dt:.3g} s, too short for max_delay "
                         f"{max_delay:.3g} s (need more than 2 * max_delay)")
    width = max(1, int(round(velocity_smoothing / dt)))
    va = np.gradient(_smooth(a, width), dt, axis=0)
    vb = np.gradient(_smooth(b, width), dt, axis=0)
    warnings: list[str] = []
    # 1. overlap of motion
    moving = np.ones(n, dtype=bool)
    for v in (va, vb):
        speed = np.linalg.norm(v, axis=1)
        ref = float(np.percentile(speed, 95))
        if ref > 0:
            moving &= speed > motion_fraction * ref
    idx = np.flatnonzero(moving)
    if idx.size < 4:
        return DelayEstimate(0.0, 0.0, float("nan"), float("nan"), 2 * dt,
                             warnings=["the signals do not move together: no delay can be "
                                       "estimated (0 assumed)"])
    lo, hi = max(int(idx[0]), m), min(int(idx[-1]) + 1, n - m)
    if hi - lo < 4:
        lo, hi = m, n - m
    # 2. columns that move together
    rng = np.minimum(np.ptp(a[lo:hi], axis=0), np.ptp(b[lo:hi], axis=0))
    own = [peak(correlation_curve(a[lo - m:hi + m, c], b[lo:hi, c], m), m)[1]
           for c in range(a.shape[1])]
    cols = [c for c in range(a.shape[1])
            if rng[c] >= min_range * rng.max() and own[c] >= min_correlation]
    if not cols:
        cols = [int(np.argmax(own))]
        warnings.append(f"no column correlates above {min_correlation:g} (best "
                        f"{max(own):.3f}): the signals are not delayed copies of each other")
    # 3. the delay over the whole overlap of motion
    d, value = _pooled(a, b, m, lo, hi, cols)
    delay = d * dt
    v_delay = _pooled(va, vb, m, lo, hi, cols)[0] * dt
    # 4. confidence: the parts agree?
    count = max(1, min(int(windows), (hi - lo) // max(4 * m, 40)))
    edges = np.linspace(lo, hi, count + 1).round().astype(int)
    parts = [_pooled(a, b, m, e0, e1, cols)[0] * dt
             for e0, e1 in zip(edges[:-1], edges[1:], strict=True)]
    vparts = [_pooled(va, vb, m, e0, e1, cols)[0] * dt
              for e0, e1 in zip(edges[:-1], edges[1:], strict=True)]
    tol = max(2 * dt, 0.1 * abs(delay))
    agree = float(np.mean(np.abs(np.asarray(parts) - delay) <= tol))
    if agree < 0.5:
        warnings.append(f"only {agree:.0%} of {len(parts)} parts of the run agree within "
                        f"{tol * 1e3:.1f} ms: the delay changes along the run (parts: "
                        f"{', '.join(f'{p * 1e3:.1f}' for p in parts)} ms)")
    if abs(v_delay - delay) > tol:
        warnings.append(f"the velocities give {v_delay * 1e3:.1f} ms against {delay * 1e3:.1f} "
                        "ms from the positions: the delay is not the same at all frequencies")
    if abs(delay) > 0.9 * m * dt:
        warnings.append(f"the estimate lies at the edge of the search (+-{max_delay * 1e3:.0f} "
                        "ms): the true delay may be larger")
    return DelayEstimate(float(delay), agree, float(value), float(v_delay), tol, parts,
                         vparts, (edges[1] - edges[0]) * dt, warnings, cols,
                         ((lo - m) * dt, (hi - m) * dt))

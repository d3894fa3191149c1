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

The pipeline delay (:func:`command_delay`, :func:`pipeline_reference`)
----------------------------------------------------------------------
Between two closed-loop runs the controller hides its own latency: the positions of a
slower loop need not trail by its latency (its gains react to the error it sees). What the
hardware adds is the **pipeline delay**: from the instant the measurement a decision is made
on was sampled (the row's ``time``: the board's time stamp of the telemetry frame; on the
simulator the state's time) to the instant that decision starts acting on the plant. On the
co-simulation it is the sum of

* sensing: encoder counts sampled on the board -> telemetry frame on the UART -> host reads it;
* the host's own time (zero in the lockstep: the controller runs between two slices);
* actuation: host writes the setpoint (+ ``link_delay``) -> UART -> firmware parses it ->
  the next control tick writes the PWM register -> the plant sees it at the next slice.

:class:`~falcon_twin.backends.sim.SimBackend` applies a command over the period that starts at
the state it was decided on: its pipeline delay is zero by construction. compare reports the
HIL run's pipeline delay relative to the simulator's, from the logs alone
(:func:`command_delay` on each); :func:`pipeline_reference` measures the same quantity from
the co-simulation's own records, as the yardstick.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy import signal

from falcon_twin import kinematics
from falcon_twin import protocol as P
from falcon_twin.logs import RunLog
from falcon_twin.model import ModelIndex, build, qpos_from_angles
from falcon_twin.plant import pwm_duty
from falcon_twin.workspace import home_position

__all__ = ["DelayEstimate", "correlation_curve", "peak", "delay_in_window", "estimate_delay",
           "CommandDelay", "command_delay", "drive_gain", "drive_damping", "PipelineReference",
           "pipeline_reference"]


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


# -- the pipeline delay from a run log: command to response ---------------------------------

def drive_gain(params, theta1, *, mass_model: str = "realistic") -> np.ndarray:
    """``B (N, 3, 3)``: joint acceleration (rad/s^2) per unit PWM duty of each motor at the
    poses of the actuated angles ``theta1 (N, 3)``, from the MuJoCo model of the robot (its
    actuators are the DC motor law, linear in the duty: ``qacc(ctrl = e_j) - qacc(ctrl = 0)``
    at rest is column ``j``, eq 39-42 solved by the simulator's constrained dynamics)."""
    theta1 = np.atleast_2d(np.asarray(theta1, dtype=float))
    m = build(params, mass_model).compile()
    d = mujoco.MjData(m)
    idx = ModelIndex.of(m)
    xyz = kinematics.forward(params, theta1, guess=home_position(params)).xyz
    ik = kinematics.inverse(params, xyz)
    q = qpos_from_angles(m, xyz, ik.theta1, ik.theta2, ik.theta3)
    out = np.zeros((len(theta1), 3, 3))
    for n in range(len(theta1)):
        d.qpos[:] = q[n]
        d.qvel[:] = 0.0
        d.ctrl[:] = 0.0
        mujoco.mj_forward(m, d)
        a0 = d.qacc[idx.motor_dof].copy()
        for j in range(3):
            d.ctrl[:] = 0.0
            d.ctrl[j] = 1.0
            mujoco.mj_forward(m, d)
            out[n, :, j] = d.qacc[idx.motor_dof] - a0
    return out


def drive_damping(params, mass_model: str = "realistic") -> float:
    """``kappa``: PWM duty per joint rad/s that the motor's back-EMF and the joint's viscous
    damping take off the command (the model's actuator bias and ``dof_damping`` over its
    gain): the drive accelerates the joints by ``B (u - kappa theta')``."""
    m = build(params, mass_model).compile()
    idx = ModelIndex.of(m)
    gear = float(m.actuator_gear[0, 0])
    gain = float(m.actuator_gainprm[0, 0])
    damping = float(m.dof_damping[idx.motor_dof[0]])
    return (-float(m.actuator_biasprm[0, 2]) * gear + damping / gear) / gain


@dataclass
class CommandDelay:
    """What :func:`command_delay` found in one run log (s)."""

    delay: float  # s, measurement sampled -> its command acting on the plant (the pipeline)
    confidence: float  # share of the run's parts within ``tolerance`` of ``delay``
    method: str  # "truth" (the plant's logged angles on the host clock) or "encoders"
    gain: float  # fitted scale of the model's drive gain (1: the model's motors exactly)
    explained: float  # share of the detrended response the delayed commands explain
    actuation: float  # s, host decision -> plant (truth method; = delay with "encoders")
    sensing: float  # s, counts sampled -> host read (truth method; 0 with "encoders")
    tolerance: float = 0.0  # s
    parts: list[float] = field(default_factory=list)  # s, per part of the run
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"delay_s": self.delay, "confidence": self.confidence, "method": self.method,
                "gain": self.gain, "explained": self.explained, "actuation_s": self.actuation,
                "sensing_s": self.sensing, "tolerance_s": self.tolerance,
                "part_delays_s": list(self.parts), "warnings": list(self.warnings)}


def _interp_rows(t, x, grid):
    return np.stack([np.interp(grid, t, x[:, c]) for c in range(x.shape[1])], axis=-1)


def _response_fit(t, theta, t_dec, u, B_t, B, delays, window, sub, parts=3, damping=None):
    """RSS per delay of ``theta`` (sampled at ``t``) against the double integral of
    ``B u(. - D)`` (``u[k]`` decided at ``t_dec[k]``, held until ``t_dec[k + 1]``), each
    ``window`` detrended by a cubic per joint (what the model does not predict: gravity,
    back-EMF, coupling forces, the initial state), with one free gain over the run.
    Returns ``(rss (n_delays,), part_rss (n_delays, parts), gain (n_delays,), yy)``."""
    grid = np.arange(t_dec[0], t[-1], sub)
    Bg = B[np.clip(np.searchsorted(B_t, grid, side="right") - 1, 0, len(B_t) - 1)]
    seg = ((t - t[0]) // window).astype(int)
    part_of = np.minimum((t - t[0]) * parts // (t[-1] - t[0] + 1e-12), parts - 1).astype(int)
    projectors = []
    for s_ in np.unique(seg):
        sel = np.flatnonzero(seg == s_)
        if sel.size < 8:
            continue
        tt = (t[sel] - t[sel].mean()) / window
        q, _ = np.linalg.qr(np.vander(tt, 4))
        projectors.append((sel, q))
    keep = np.concatenate([sel for sel, _ in projectors])

    def detrend(x):
        out = np.empty((keep.size, x.shape[1]))
        k0 = 0
        for sel, q in projectors:
            y = x[sel]
            out[k0:k0 + sel.size] = y - q @ (q.T @ y)
            k0 += sel.size
        return out

    Y = detrend(theta)
    pk = part_of[keep]
    rss = np.zeros(len(delays))
    prss = np.zeros((len(delays), parts))
    gains = np.zeros(len(delays))
    for n, D in enumerate(delays):
        j = np.searchsorted(t_dec, grid - D, side="right") - 1
        ug = np.where((j >= 0)[:, None], u[np.clip(j, 0, len(u) - 1)], 0.0)
        acc = np.einsum("nij,nj->ni", Bg, ug)
        if damping is None:
            vel = np.cumsum(acc, axis=0) * sub
        else:  # theta'' = B u - M theta' (eq 39-42 with the drive's back-EMF and damping,
            # M = kappa * mean B): per eigenmode z' = -lam z + f, discretised exactly
            lam, V, Vinv = damping
            f = acc @ Vinv.T
            z = np.empty_like(f)
            for i, li in enumerate(lam):
                a1 = np.exp(-li * sub)
                b1 = (1.0 - a1) / li if li > 1e-12 else sub
                z[:, i] = signal.lfilter([b1], [1.0, -a1], f[:, i])
            vel = np.real(z @ V.T)
        pos = np.cumsum(vel, axis=0) * sub
        S = detrend(_interp_rows(grid, pos, t))
        g = float(np.sum(Y * S) / max(np.sum(S * S), 1e-300))
        r = ((Y - g * S) ** 2).sum(axis=1)
        rss[n] = r.sum()
        gains[n] = g
        prss[n] = np.bincount(pk, weights=r, minlength=parts)[:parts]
    return rss, prss, gains, float(np.sum(Y * Y))


def _curve_min(delays, rss) -> float:
    j = int(np.argmin(rss))
    if 0 < j < len(rss) - 1:
        y0, y1, y2 = rss[j - 1], rss[j], rss[j + 1]
        den = y0 - 2 * y1 + y2
        if den > 0:
            return float(delays[j] + 0.5 * (y0 - y2) / den * (delays[1] - delays[0]))
    return float(delays[j])


def command_delay(log, *, max_delay: float = 0.03, step: float = 2.5e-4,
                  window: float = 0.1, parts: int = 3, method: str = "auto",
                  mass_model: str = "realistic") -> CommandDelay:
    """The pipeline delay of one run log (see the module docstring): the delay ``D`` at which
    the logged commands, acting on the model of the robot, best explain its measured motion.

    Row ``k`` holds the measurement the controller decided on at ``time[k]`` and, in ``cmd``,
    the command in force when it arrived (decided on row ``k - 1``); so the decision of row
    ``k`` is ``cmd[k + 1]``, held one period. Its effect on the joints is the double integral
    of ``B(theta) u(t - D)`` (:func:`drive_gain`, eq 39-42 through the simulator); over each
    ``window`` a cubic per joint takes up what the commands do not explain (gravity, the
    coupling forces, the initial state; the back-EMF and damping the commands' own motion
    meets are in the model, :func:`drive_damping`), and one gain over the run the model's
    scale. ``D`` minimises the residual over ``[-max_delay / 4, max_delay]``, refined below
    ``step`` by a parabola.

    ``method``: ``"truth"`` fits the plant's logged angles (``theta1_true``, a simulator or
    the co-simulation), on the clock they were sampled on (``host_time`` where logged, else
    ``time``), which gives the actuation delay from the host's decision; the sensing delay is
    the lag of the encoder angles behind those angles (:func:`estimate_delay`), and ``delay``
    their sum. ``"encoders"`` fits the encoder angles on the row times directly (hardware:
    the quantisation of the counts swamps much of a smooth run's signal; the confidence says
    so). ``"auto"``: truth where the log has it.
    """
    if not isinstance(log, RunLog):
        raise TypeError(f"command_delay takes a RunLog, got {type(log).__name__}")
    if method not in ("auto", "truth", "encoders"):
        raise ValueError(f"method must be 'auto', 'truth' or 'encoders', got {method!r}")
    if not max_delay > 0 or not step > 0:
        raise ValueError(f"max_delay and step must be positive, got {max_delay!r}, {step!r}")
    t = np.asarray(log.time, dtype=float)
    if len(t) < 50 or np.any(np.diff(t) <= 0):
        raise ValueError(f"{log.path}: need at least 50 rows on increasing times, got {len(t)}")
    cmd = log.command
    u = np.vstack([cmd[1:], cmd[-1:]])  # decided on row k
    if not np.all(np.isfinite(u)) or np.ptp(u, axis=0).max() < 1e-6:
        raise ValueError(f"{log.path}: the commands do not vary: no pipeline delay to find")
    if log.data["mode"].max() > 0:
        raise ValueError(f"{log.path}: velocity setpoints: the drive model needs PWM duties")
    enc = log.theta1
    truth = log.theta1_true
    have_truth = bool(np.all(np.isfinite(truth)))
    if method == "truth" and not have_truth:
        raise ValueError(f"{log.path}: no plant truth (theta1_true) in this log")
    use_truth = have_truth and method != "encoders"
    host = log.host_time
    clock = host if use_truth and np.all(np.isfinite(host)) else t
    if np.any(np.diff(clock) <= 0):
        clock = t
    theta = truth if use_truth else enc
    dt = float(np.median(np.diff(t)))
    ks = np.arange(0, len(t), max(1, int(round(0.05 / dt))))
    B = drive_gain(log.params, enc[ks], mass_model=mass_model)
    delays = np.arange(-0.25 * max_delay, max_delay + 0.5 * step, step)
    m = int(np.ceil(max_delay / dt)) + 1
    sl = slice(m, len(t) - m)
    lam, V = np.linalg.eig(drive_damping(log.params, mass_model) * B.mean(axis=0))
    damping = (np.real(lam), V, np.linalg.inv(V))

    def fit(ds):
        return _response_fit(clock[sl], theta[sl], clock, u, clock[ks], B, ds, window,
                             min(1e-4, dt / 8), parts, damping)

    # coarse (1 ms) over the whole search, then ``step`` within 2 ms of the coarse minimum
    coarse = np.arange(delays[0], delays[-1] + 5e-4, 1e-3)
    c_rss = fit(coarse)[0]
    c0 = coarse[int(np.argmin(c_rss))]
    delays = delays[np.abs(delays - c0) <= 2e-3 + 1e-9]
    rss, prss, gains, yy = fit(delays)
    d = _curve_min(delays, rss)
    j = int(np.argmin(rss))
    part_d = [_curve_min(delays, prss[:, p]) for p in range(prss.shape[1])]
    warnings: list[str] = []
    sensing = 0.0
    if use_truth:
        grid = np.arange(clock[0], clock[-1], dt)
        est = estimate_delay(_interp_rows(clock, truth, grid), _interp_rows(clock, enc, grid),
                             dt, max_delay=max(4 * dt, 0.01))
        sensing = est.delay
        warnings += [f"sensing (encoders behind the plant's angles): {w}" for w in est.warnings]
    total = d + sensing
    tol = max(5e-4, 0.1 * abs(d))
    conf = float(np.mean(np.abs(np.asarray(part_d) - d) <= tol))
    explained = float(1.0 - rss[j] / yy) if yy > 0 else 0.0
    if conf < 0.5:
        warnings.append(f"only {conf:.0%} of {len(part_d)} parts of the run agree within "
                        f"{tol * 1e3:.1f} ms (parts: {', '.join(f'{p * 1e3:.1f}' for p in part_d)}"
                        " ms)")
    if explained < 0.1:
        warnings.append(f"the delayed commands explain only {explained:.0%} of the detrended "
                        "motion: the run carries little timing (a smooth command, or encoder "
                        "quantisation above the commands' effect)")
    if c0 >= coarse[-1] - 1e-9 or c0 <= coarse[0] + 1e-9:
        warnings.append(f"the estimate lies at the edge of the search ({coarse[0] * 1e3:.1f} .. "
                        f"{coarse[-1] * 1e3:.1f} ms)")
    if not 0.5 < gains[j] < 2.0:
        warnings.append(f"the fitted drive gain is {gains[j]:.2f} x the model's: the model "
                        "does not describe this robot's motors well")
    return CommandDelay(float(total), conf, "truth" if use_truth else "encoders",
                        float(gains[j]), explained, float(d), float(sensing), tol, part_d,
                        warnings)


# -- the yardstick: the pipeline measured from the co-simulation's own records --------------

@dataclass
class PipelineReference:
    """The pipeline delay of a co-simulated run, from the co-simulation's records (s):
    ``(mean, standard deviation)`` of each part over the commands whose effect is visible."""

    total: tuple[float, float]  # counts sampled -> the plant's duty changes
    sensing: tuple[float, float]  # counts sampled -> host read the frame
    host: tuple[float, float]  # host read -> host wrote the command
    actuation: tuple[float, float]  # host wrote -> the plant's duty changes
    commands: int  # setpoints measured
    outliers: int  # setpoints matched to a slice too far from the median, left out
    sample_offset: float  # s, emulated time of the counts' sampling - the frame's stamp

    def to_dict(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in self.__dict__.items()}


def _decoded(chunks):
    """``(time, message)`` for every valid frame in ``chunks`` of ``(time, bytes)`` (a
    direction of the co-simulation's recorded link); undecodable frames are skipped."""
    parser = P.FrameParser()
    for when, data in chunks:
        for f in parser.feed(data):
            try:
                yield when, P.decode(f)
            except P.ProtocolError:
                continue


def pipeline_reference(cosim, *, after: float = 0.0) -> PipelineReference:
    """Measures the pipeline (module docstring) of a run on ``cosim``
    (:class:`~falcon_twin.backends.hil.CoSimulation`, ``record = True`` for the whole run)
    from its own records, not from any log:

    * each telemetry frame: its board time stamp, and the emulated time the host could read
      it (the end of the slice its last byte left the UART in, ``cosim.received``);
    * the board clock against emulated time: the counts of every frame against the plant's
      angles (``cosim.history``, linear within a slice as the emulator drives the encoder
      pins) give the emulated instant the counts were sampled, ``stamp + sample_offset``
      (least squares over the offset, 10 us grid, scale and zero per joint free);
    * each PWM setpoint the host wrote (``cosim.sent``) and the frame it was decided on (the
      last frame that arrived by then);
    * the slice at which the plant's duty (``history``) first changes to that setpoint's
      value, on a motor where the setpoint changed.

    ``after``: only setpoints written after this emulated time (s)."""
    if not cosim.history or not cosim.received or not cosim.sent:
        raise ValueError("the co-simulation recorded nothing: set cosim.record = True before "
                         "the run")
    frames = [(when, m.time_us, m.counts) for when, m in _decoded(cosim.received)
              if isinstance(m, P.Telemetry)]
    cmds = []
    for when, m in _decoded(cosim.sent):
        if isinstance(m, P.SetPwm) and (not cmds or when > cmds[-1][0] + 1e-12):
            cmds.append((when, np.asarray(m.pwm, dtype=float)))  # first of a period
    if len(frames) < 20 or len(cmds) < 20:
        raise ValueError(f"too few records: {len(frames)} telemetry frames, {len(cmds)} PWM "
                         "setpoints")
    arrive = np.array([f[0] for f in frames])
    stamp = np.unwrap(np.array([f[1] for f in frames], dtype=float), period=2.0**32) * 1e-6
    counts = np.array([f[2] for f in frames], dtype=float)
    hs = np.array([h[0] for h in cosim.history])
    slice_ = float(np.median(np.diff(hs)))
    h_end = hs + slice_
    h_theta = np.array([h[2] for h in cosim.history])
    h_duty = np.array([h[1] for h in cosim.history])
    # the counts' sampling instant: least squares over the board clock's offset
    moving = stamp > stamp[0] + 0.2 * (stamp[-1] - stamp[0])
    best = (np.inf, 0.0)
    for off in np.arange(-1e-3, 3e-3, 1e-5):
        th = _interp_rows(h_end, h_theta, stamp[moving] + off)
        err = 0.0
        for c in range(3):
            X = np.column_stack([th[:, c], np.ones(th.shape[0])])
            coef = np.linalg.lstsq(X, counts[moving, c], rcond=None)[0]
            err += float(np.sum((counts[moving, c] - X @ coef) ** 2))
        best = min(best, (err, float(off)))
    offset = best[1]
    sample = stamp + offset
    tot, sen, hst, act = [], [], [], []
    for k in range(1, len(cmds)):
        when, pwm = cmds[k]
        if when < after:
            continue
        changed = np.abs(pwm - cmds[k - 1][1]) >= 1
        if not changed.any():
            continue
        want = pwm_duty(pwm)  # what the co-simulation's PWM reader reports
        j0 = int(np.searchsorted(hs, when - 1e-9))
        hit = None
        for j in range(max(j0, 1), min(j0 + 200, len(hs))):
            now_ok = np.all(np.abs(h_duty[j, changed] - want[changed]) < 1e-6)
            was = np.all(np.abs(h_duty[j - 1, changed] - want[changed]) < 1e-6)
            if now_ok and not was:
                hit = j
                break
        i = int(np.searchsorted(arrive, when + 1e-9)) - 1
        if hit is None or i < 0:
            continue
        tot.append(hs[hit] - sample[i])
        sen.append(arrive[i] - sample[i])
        hst.append(when - arrive[i])
        act.append(hs[hit] - when)
    if len(tot) < 10:
        raise ValueError(f"only {len(tot)} setpoints reached the plant visibly: nothing to "
                         "measure")

    # a setpoint equal to one still in flight can be matched to the wrong slice: the inliers
    # lie within 2 ms (or 4 robust deviations) of the median total
    tot = np.asarray(tot)
    med = float(np.median(tot))
    ok = np.abs(tot - med) <= max(2e-3, 4 * 1.4826 * float(np.median(np.abs(tot - med))))

    def ms(x):
        x = np.asarray(x)[ok]
        return (float(x.mean()), float(x.std()))

    return PipelineReference(ms(tot), ms(sen), ms(hst), ms(act), int(ok.sum()),
                             int((~ok).sum()), offset)

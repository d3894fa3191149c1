"""Simulation against reality: align two run logs in time, measure how far apart they are.

``compare(sim, real)``

1. resamples both logs' measured actuated angles onto one uniform grid;
2. estimates the delay of ``real`` behind ``sim`` by cross-correlating the joint velocities
   (the angles' time derivatives, so slow drifts do not dominate), summed over the joints
   (``scipy.signal.correlate`` / ``correlation_lags``), refined below one sample by a
   parabola through the peak and its two neighbours;
3. shifts ``real`` by that delay and evaluates, over the overlap, per-joint RMSE and maximum
   error of theta1 and the Cartesian RMSE and maximum of the platform position (forward
   geometry of each log's measured angles, so both sides are "what the encoders saw").

``write_report(result, out)`` draws the overlay and error plots (PNG, matplotlib Agg) and a
one-page self-contained HTML report (the PNGs embedded), plus ``compare.json``.
"""

from __future__ import annotations

import base64
import html
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal

from falcon_twin import kinematics
from falcon_twin.logs import RunLog

__all__ = ["CompareResult", "estimate_delay", "compare", "write_report"]


def _uniform(t: np.ndarray, x: np.ndarray, dt: float, t0: float, t1: float) -> tuple:
    grid = np.arange(t0, t1 + 0.5 * dt, dt)
    return grid, np.stack([np.interp(grid, t, x[:, k]) for k in range(x.shape[1])], axis=-1)


def _check(name: str, t, x) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    if t.ndim != 1 or x.shape[0] != t.shape[0] or t.shape[0] < 4:
        raise ValueError(f"{name}: need at least 4 samples of matching times and values, got "
                         f"times {t.shape} and values {x.shape}")
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{name}: times must increase strictly")
    ok = np.all(np.isfinite(x), axis=1)
    if ok.sum() < 4:
        raise ValueError(f"{name}: fewer than 4 finite samples")
    return t[ok], x[ok]


def estimate_delay(t_sim, x_sim, t_real, x_real, *, max_delay: float = 0.2,
                   dt: float | None = None) -> float:
    """Delay (s) of ``x_real`` behind ``x_sim``: ``x_real(t) ~ x_sim(t - delay)``.

    ``x_*`` are ``(N,)`` or ``(N, k)`` samples at times ``t_*`` (s); the velocities of all
    columns are cross-correlated (summed) on a uniform grid of step ``dt`` (default: the
    finer median step of the two), within ``+-max_delay``; sub-sample by parabolic
    interpolation of the correlation peak.
    """
    t_sim, x_sim = _check("sim", t_sim, x_sim)
    t_real, x_real = _check("real", t_real, x_real)
    if x_sim.shape[1] != x_real.shape[1]:
        raise ValueError(f"sim and real have {x_sim.shape[1]} and {x_real.shape[1]} columns")
    if not max_delay > 0:
        raise ValueError(f"max_delay must be positive, got {max_delay!r}")
    if dt is None:
        dt = float(min(np.median(np.diff(t_sim)), np.median(np.diff(t_real))))
    t0, t1 = max(t_sim[0], t_real[0]), min(t_sim[-1], t_real[-1])
    if t1 - t0 < 4 * dt:
        raise ValueError(f"the logs overlap for only {max(t1 - t0, 0.0):.3g} s")
    _, a = _uniform(t_sim, x_sim, dt, t0, t1)
    _, b = _uniform(t_real, x_real, dt, t0, t1)
    a = np.gradient(a, dt, axis=0)
    b = np.gradient(b, dt, axis=0)
    a -= a.mean(axis=0)
    b -= b.mean(axis=0)
    m = int(np.ceil(max_delay / dt))
    n = len(a)
    if n - 2 * m < 4:
        raise ValueError(f"the logs overlap for {n * dt:.3g} s, too short for max_delay "
                         f"{max_delay:.3g} s (need more than 2 * max_delay)")
    # Normalised cross-correlation: a fixed window of real against sim shifted by every lag
    # in +-m samples (mode "valid"), each lag divided by the norms of the samples it uses, so
    # few-period signals do not bias the peak.
    win = b[m:n - m]
    corr = sum(signal.correlate(a[:, k], win[:, k], mode="valid") for k in range(a.shape[1]))
    lags = signal.correlation_lags(n, len(win), mode="valid")  # start of sim's segment
    energy = np.concatenate([[0.0], np.cumsum(np.sum(a**2, axis=1))])
    seg = energy[lags + len(win)] - energy[lags]
    corr = corr / np.sqrt(np.maximum(seg, 1e-300) * np.sum(win**2))
    delays = m - lags  # real's sample n + m matches sim's sample n + lag
    i = int(np.argmax(corr))
    shift = 0.0
    if 0 < i < len(corr) - 1:
        y0, y1, y2 = corr[i - 1], corr[i], corr[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            shift = 0.5 * (y0 - y2) / den  # vertex of the parabola through three points
    # lags ascend, so delays descend: a step of +1 in i is a step of -1 in delay
    return float((delays[i] - shift) * dt)


@dataclass
class CompareResult:
    """Metrics of a comparison; angles in rad, positions in m, times in s."""

    sim_path: str
    real_path: str
    delay: float  # s, real behind sim
    overlap: float  # s, compared duration
    rmse_joint: list[float]  # rad, per joint
    max_joint: list[float]  # rad, per joint
    rmse_xyz: float  # m, RMS of the Cartesian error norm
    max_xyz: float  # m, largest Cartesian error norm
    rmse_axis: list[float]  # m, per axis x, y, z
    series: dict = field(default_factory=dict, repr=False)  # aligned arrays, for the plots

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("series")
        return d


def _fk(log: RunLog, theta1: np.ndarray) -> np.ndarray:
    from falcon_twin.model import home_position

    return kinematics.forward(log.params, theta1, guess=home_position(log.params)).xyz


def compare(sim: RunLog, real: RunLog, *, max_delay: float = 0.2,
            delay: float | None = None) -> CompareResult:
    """Aligns ``real`` on ``sim`` (delay estimated unless given) and measures the errors of the
    measured actuated angles and of the platform position (see the module docstring)."""
    for name, log in (("sim", sim), ("real", real)):
        if len(log) < 4:
            raise ValueError(f"{name} log {log.path} has {len(log)} rows; need at least 4")
    ts, xs = _check("sim", sim.time, sim.theta1)
    tr, xr = _check("real", real.time, real.theta1)
    if delay is None:
        delay = estimate_delay(ts, xs, tr, xr, max_delay=max_delay)
    t_al = tr - delay  # real's samples on sim's clock
    keep = (t_al >= ts[0]) & (t_al <= ts[-1])
    if keep.sum() < 4:
        raise ValueError(f"after a delay of {delay * 1e3:.2f} ms the logs do not overlap")
    t = t_al[keep]
    real_th = xr[keep]
    sim_th = np.stack([np.interp(t, ts, xs[:, k]) for k in range(3)], axis=-1)
    err = real_th - sim_th
    sim_xyz, real_xyz = _fk(sim, sim_th), _fk(real, real_th)
    exyz = real_xyz - sim_xyz
    ok = np.all(np.isfinite(exyz), axis=1)
    norm = np.linalg.norm(exyz[ok], axis=1)
    return CompareResult(
        sim_path=str(sim.path), real_path=str(real.path), delay=float(delay),
        overlap=float(t[-1] - t[0]),
        rmse_joint=np.sqrt(np.mean(err**2, axis=0)).tolist(),
        max_joint=np.max(np.abs(err), axis=0).tolist(),
        rmse_xyz=float(np.sqrt(np.mean(norm**2))) if norm.size else float("nan"),
        max_xyz=float(norm.max()) if norm.size else float("nan"),
        rmse_axis=np.sqrt(np.mean(exyz[ok] ** 2, axis=0)).tolist(),
        series={"t": t, "sim_theta1": sim_th, "real_theta1": real_th, "sim_xyz": sim_xyz,
                "real_xyz": real_xyz},
    )


def _plots(result: CompareResult, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.series
    t = s["t"]
    paths = []
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    for k in range(3):
        axes[k, 0].plot(t, np.degrees(s["sim_theta1"][:, k]), label="sim")
        axes[k, 0].plot(t, np.degrees(s["real_theta1"][:, k]), "--", label="real (aligned)")
        axes[k, 0].set_ylabel(f"theta1_{k + 1} (deg)")
        axes[k, 1].plot(t, np.degrees(s["real_theta1"][:, k] - s["sim_theta1"][:, k]), "C3")
        axes[k, 1].set_ylabel("real - sim (deg)")
    axes[0, 0].legend()
    axes[-1, 0].set_xlabel("time (s, sim clock)")
    axes[-1, 1].set_xlabel("time (s, sim clock)")
    fig.suptitle(f"actuated angles, real delayed by {result.delay * 1e3:.2f} ms")
    fig.tight_layout()
    paths.append(out / "joints.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)

    fig, axes = plt.subplots(4, 1, figsize=(10, 8), sharex=True)
    for k, axis in enumerate("xyz"):
        axes[k].plot(t, 1e3 * s["sim_xyz"][:, k], label="sim")
        axes[k].plot(t, 1e3 * s["real_xyz"][:, k], "--", label="real (aligned)")
        axes[k].set_ylabel(f"{axis} (mm)")
    axes[0].legend()
    axes[3].plot(t, 1e3 * np.linalg.norm(s["real_xyz"] - s["sim_xyz"], axis=1), "C3")
    axes[3].set_ylabel("|error| (mm)")
    axes[3].set_xlabel("time (s, sim clock)")
    fig.suptitle("platform position (forward geometry of the measured angles)")
    fig.tight_layout()
    paths.append(out / "cartesian.png")
    fig.savefig(paths[-1], dpi=90)
    plt.close(fig)
    return paths


def write_report(result: CompareResult, out, *, title: str = "falcon-twin compare",
                 sim_meta: dict | None = None, real_meta: dict | None = None) -> Path:
    """Writes ``joints.png``, ``cartesian.png``, ``compare.json`` and the one-page
    ``report.html`` (images embedded) into folder ``out``; returns the report's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pngs = _plots(result, out)
    (out / "compare.json").write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    rows = "".join(
        f"<tr><td>joint {k + 1}</td><td>{np.degrees(result.rmse_joint[k]):.4f}</td>"
        f"<td>{np.degrees(result.max_joint[k]):.4f}</td></tr>" for k in range(3))
    metas = ""
    for name, meta in (("sim", sim_meta), ("real", real_meta)):
        if meta:
            keep = {k: meta.get(k) for k in ("backend", "firmware_version", "code_revision",
                                             "experiment", "gains") if k in meta}
            metas += f"<p><b>{name}</b>: <code>{html.escape(json.dumps(keep))}</code></p>"
    imgs = "".join(
        f'<img alt="{p.stem}" src="data:image/png;base64,'
        f'{base64.b64encode(p.read_bytes()).decode()}" style="max-width:100%">' for p in pngs)
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:60em}}
td,th{{border:1px solid #aaa;padding:2px 8px}}table{{border-collapse:collapse}}</style></head>
<body><h1>{html.escape(title)}</h1>
<p>sim: <code>{html.escape(result.sim_path)}</code><br>
real: <code>{html.escape(result.real_path)}</code></p>{metas}
<p>Estimated delay of real behind sim (velocity cross-correlation):
<b>{result.delay * 1e3:.2f} ms</b>; compared over {result.overlap:.2f} s.</p>
<table><tr><th></th><th>RMSE (deg)</th><th>max |error| (deg)</th></tr>{rows}
<tr><td>platform</td><td>{result.rmse_xyz * 1e3:.3f} mm</td>
<td>{result.max_xyz * 1e3:.3f} mm</td></tr></table>
<p>Per axis RMSE (mm): x {result.rmse_axis[0] * 1e3:.3f}, y {result.rmse_axis[1] * 1e3:.3f},
z {result.rmse_axis[2] * 1e3:.3f}.</p>
{imgs}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path

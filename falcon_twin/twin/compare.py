"""Simulation against reality: align two run logs in time, measure how far apart they are.

``compare(sim, real)``

1. puts both logs on one clock (their own time stamps, or, for two runs of the same
   reference, each log's time from its first row) and resamples their measured actuated
   angles onto one uniform grid;
2. estimates the delay of ``real`` behind ``sim`` with the project's one delay estimator
   (:func:`falcon_twin.twin.delay.estimate_delay`: normalised cross-correlation of the
   platform positions, forward geometry of the measured angles, over the overlap of motion and
   the axes both logs move on; the run's parts and the velocities as checks), with its
   confidence;
   This is the *positions' lag* (``result.delay``), what aligns the two runs; between two
   closed-loop runs it is not the hardware's latency (a controller hides its own);
3. the *pipeline delay* of ``real`` relative to ``sim`` (``result.pipeline_delay``):
   :func:`falcon_twin.twin.delay.command_delay` on each log (command to response through the
   robot's model) and their difference; computed for two runs of one reference (clock
   ``"start"``) whose logs carry PWM commands, or when asked (``pipeline=True``);
4. shifts ``real`` by the positions' lag and evaluates, over the overlap, per-joint RMSE and maximum
   error of theta1 and the Cartesian RMSE and maximum of the platform position (forward
   geometry of each log's measured angles, so both sides are "what the encoders saw"); the
   same at zero delay, with a warning when the alignment makes the error larger.

``write_report(result, out)`` draws the overlay and error plots (PNG, matplotlib Agg) and a
one-page self-contained HTML report (the PNGs embedded), plus ``compare.json``.
"""

from __future__ import annotations

import base64
import html
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from falcon_twin import kinematics
from falcon_twin.jsonio import write_json
from falcon_twin.logs import RunLog
from falcon_twin.twin.delay import DelayEstimate, command_delay, estimate_delay
from falcon_twin.workspace import home_position

__all__ = ["CompareResult", "delay_between", "pipeline_between", "compare", "write_report"]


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


def delay_between(t_sim, x_sim, t_real, x_real, *, max_delay: float = 0.2,
                  dt: float | None = None) -> DelayEstimate:
    """Delay (s) of ``x_real`` behind ``x_sim``: ``x_real(t) ~ x_sim(t - delay)``, with its
    confidence (:func:`falcon_twin.twin.delay.estimate_delay`: windows over the overlap, the
    positions' median, the velocities as a check).

    ``x_*`` are ``(N,)`` or ``(N, k)`` samples at times ``t_*`` (s), resampled on a uniform
    grid of step ``dt`` (default: the finer median step of the two) over their overlap;
    searched within ``+-max_delay``.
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
    return estimate_delay(a, b, dt, max_delay=max_delay)


@dataclass
class CompareResult:
    """Metrics of a comparison; angles in rad, positions in m, times in s."""

    sim_path: str
    real_path: str
    delay: float  # s, the positions' lag of real behind sim (the alignment)
    overlap: float  # s, compared duration
    rmse_joint: list[float]  # rad, per joint
    max_joint: list[float]  # rad, per joint
    rmse_xyz: float  # m, RMS of the Cartesian error norm
    max_xyz: float  # m, largest Cartesian error norm
    rmse_axis: list[float]  # m, per axis x, y, z
    #: "absolute" (both logs' own time stamps) or "start" (each log's time from its first row:
    #: two runs of the same reference, each on its controller's clock)
    clock: str = "absolute"
    confidence: float | None = None  # of the delay estimate, [0, 1] (None: delay given)
    delay_estimate: dict = field(default_factory=dict)  # DelayEstimate.to_dict()
    rmse_xyz_unaligned: float = float("nan")  # m, the same at zero delay
    rmse_joint_unaligned: list[float] = field(default_factory=list)  # rad
    warnings: list[str] = field(default_factory=list)
    #: s, real's pipeline delay minus sim's (measurement sampled -> its command acting on the
    #: plant; :func:`falcon_twin.twin.delay.command_delay`); None when not estimated
    pipeline_delay: float | None = None
    pipeline_confidence: float | None = None  # the smaller of the two logs' confidences
    pipeline_method: str = ""  # how it was estimated, in words
    pipeline: dict = field(default_factory=dict)  # {"sim": ..., "real": ...} CommandDelay dicts
    series: dict = field(default_factory=dict, repr=False)  # aligned arrays, for the plots

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("series")
        return d


def _fk(log: RunLog, theta1: np.ndarray) -> np.ndarray:
    return kinematics.forward(log.params, theta1, guess=home_position(log.params)).xyz


def _has_reference(log: RunLog) -> bool:
    ref = log.reference
    ok = np.all(np.isfinite(ref), axis=1)
    return bool(ok.mean() > 0.5 and np.ptp(ref[ok], axis=0).max() > 1e-6)


def _aligned(sim: RunLog, real: RunLog, ts, xs, tr, xr, delay: float) -> dict:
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
    return {
        "overlap": float(t[-1] - t[0]),
        "rmse_joint": np.sqrt(np.mean(err**2, axis=0)).tolist(),
        "max_joint": np.max(np.abs(err), axis=0).tolist(),
        "rmse_xyz": float(np.sqrt(np.mean(norm**2))) if norm.size else float("nan"),
        "max_xyz": float(norm.max()) if norm.size else float("nan"),
        "rmse_axis": np.sqrt(np.mean(exyz[ok] ** 2, axis=0)).tolist(),
        "series": {"t": t, "sim_theta1": sim_th, "real_theta1": real_th, "sim_xyz": sim_xyz,
                   "real_xyz": real_xyz},
    }


def _varying_pwm(log: RunLog) -> bool:
    cmd = log.command
    return bool(np.all(np.isfinite(cmd)) and np.ptp(cmd, axis=0).max() > 1e-6
                and log.data["mode"].max() == 0)


def pipeline_between(sim: RunLog, real: RunLog, *, max_delay: float = 0.03) -> dict:
    """The pipeline delay of ``real`` relative to ``sim`` from the logs alone:
    :func:`~falcon_twin.twin.delay.command_delay` on each and their difference, with the
    confidence (the smaller one) and the method."""
    a = command_delay(sim, max_delay=max_delay)
    b = command_delay(real, max_delay=max_delay)
    method = (f"command to response through the robot's model (sim: {a.method}, real: "
              f"{b.method})")
    return {"delay": b.delay - a.delay, "confidence": min(a.confidence, b.confidence),
            "method": method, "sim": a.to_dict(), "real": b.to_dict(),
            "warnings": [f"pipeline, sim log: {w}" for w in a.warnings]
            + [f"pipeline, real log: {w}" for w in b.warnings]}


def compare(sim: RunLog, real: RunLog, *, max_delay: float = 0.2,
            delay: float | None = None, clock: str = "auto",
            pipeline: bool | None = None) -> CompareResult:
    """Aligns ``real`` on ``sim`` (delay estimated unless given) and measures the errors of the
    measured actuated angles and of the platform position (see the module docstring).

    ``clock``: ``"absolute"`` compares the logs' time stamps as they are (a replay of a log on
    its own times); ``"start"`` puts each log on the clock of its first row (two runs of the
    same reference: on hardware the board's clock starts at its reset, on the simulator at
    zero); ``"auto"``: ``"start"`` when both logs carry a reference, else ``"absolute"``.
    ``pipeline``: estimate the pipeline delay (None: for two runs of one reference, clock
    ``"start"``, whose logs hold varying PWM commands).
    Warnings (``result.warnings``) say when the estimate is not to be trusted: windows that
    disagree, velocities that disagree with the positions, references on different clocks, or
    an alignment that makes the error larger than no alignment at all.
    """
    if clock not in ("auto", "absolute", "start"):
        raise ValueError(f"clock must be 'auto', 'absolute' or 'start', got {clock!r}")
    for name, log in (("sim", sim), ("real", real)):
        if len(log) < 4:
            raise ValueError(f"{name} log {log.path} has {len(log)} rows; need at least 4")
    if clock == "auto":
        clock = "start" if _has_reference(sim) and _has_reference(real) else "absolute"
    ts, xs = _check("sim", sim.time, sim.theta1)
    tr, xr = _check("real", real.time, real.theta1)
    warnings: list[str] = []
    if clock == "start":
        ts, tr = ts - sim.time[0], tr - real.time[0]
        if _has_reference(sim) and _has_reference(real):
            ok_s = np.all(np.isfinite(sim.reference), axis=1)
            ok_r = np.all(np.isfinite(real.reference), axis=1)
            try:
                ref = delay_between(sim.time[ok_s] - sim.time[0], sim.reference[ok_s],
                                    real.time[ok_r] - real.time[0], real.reference[ok_r],
                                    max_delay=max_delay)
                step = float(np.median(np.diff(ts)))
                if abs(ref.delay) > 1.5 * step:
                    warnings.append(f"the logs' references are {ref.delay * 1e3:.1f} ms apart on "
                                    "their start clocks: they are not the same reference run "
                                    "from the first row")
            except ValueError:
                pass
    est = None
    if delay is None:
        # on the platform positions (forward geometry of the measured angles): an offset that
        # depends on the pose (a sag under gravity) shifts joint angles differently along
        # the path, but stays on one axis in Cartesian space, which the estimator leaves out
        est = delay_between(ts, _fk(sim, xs), tr, _fk(real, xr), max_delay=max_delay)
        delay = est.delay
        warnings += est.warnings
    pipe = None
    if pipeline is None:
        pipeline = clock == "start" and _varying_pwm(sim) and _varying_pwm(real)
    if pipeline:
        pipe = pipeline_between(sim, real)
        warnings += pipe["warnings"]
    al = _aligned(sim, real, ts, xs, tr, xr, float(delay))
    raw = _aligned(sim, real, ts, xs, tr, xr, 0.0)
    if al["rmse_xyz"] > raw["rmse_xyz"]:
        warnings.append(f"aligning by {delay * 1e3:.2f} ms makes the platform RMSE larger "
                        f"({raw['rmse_xyz'] * 1e3:.3f} mm unaligned, {al['rmse_xyz'] * 1e3:.3f} "
                        "mm aligned): the delay does not describe these logs")
    return CompareResult(
        sim_path=str(sim.path), real_path=str(real.path), delay=float(delay),
        overlap=al["overlap"], rmse_joint=al["rmse_joint"], max_joint=al["max_joint"],
        rmse_xyz=al["rmse_xyz"], max_xyz=al["max_xyz"], rmse_axis=al["rmse_axis"],
        clock=clock, confidence=None if est is None else est.confidence,
        delay_estimate={} if est is None else est.to_dict(),
        rmse_xyz_unaligned=raw["rmse_xyz"], rmse_joint_unaligned=raw["rmse_joint"],
        warnings=warnings, series={**al["series"], "unaligned": raw["series"]},
        pipeline_delay=None if pipe is None else pipe["delay"],
        pipeline_confidence=None if pipe is None else pipe["confidence"],
        pipeline_method="" if pipe is None else pipe["method"],
        pipeline={} if pipe is None else {k: pipe[k] for k in ("sim", "real")},
    )


def _case(meta: dict | None, path: str) -> dict:
    """What names a run in the report: its label, controller gains, backend, encoders, ..."""
    meta = meta or {}
    case = meta.get("case") if isinstance(meta.get("case"), dict) else {}
    label = case.get("label") or meta.get("label") or meta.get("case") or Path(path).stem
    gains = meta.get("gains")
    if gains is None and case:
        gains = {k: case[k] for k in ("kp", "kd", "ki") if k in case}
    if isinstance(gains, dict):
        gains = ", ".join(f"{k} {v:g}" if isinstance(v, int | float) else f"{k} {v}"
                          for k, v in gains.items())
    out = {"label": str(label), "backend": meta.get("backend"),
           "experiment": meta.get("experiment"), "gains": gains,
           "encoders": meta.get("encoder_mode"), "robot": (meta.get("params") or {}).get("name"),
           "firmware": meta.get("firmware_version"), "code revision": meta.get("code_revision"),
           "log": path}
    return {k: v for k, v in out.items() if v not in (None, "", {})}


def _names(result: CompareResult, sim_meta, real_meta) -> tuple[str, str]:
    a = _case(sim_meta, result.sim_path)
    b = _case(real_meta, result.real_path)
    fmt = lambda c: c["label"] + (f" ({c['backend']})" if "backend" in c else "")  # noqa: E731
    return fmt(a), fmt(b)


def _unaligned_stats(result: CompareResult) -> dict:
    u = result.series.get("unaligned")
    if not u:
        return {}
    err = u["real_theta1"] - u["sim_theta1"]
    norm = np.linalg.norm(u["real_xyz"] - u["sim_xyz"], axis=1)
    norm = norm[np.isfinite(norm)]
    return {"max_joint": np.max(np.abs(err), axis=0).tolist(),
            "max_xyz": float(norm.max()) if norm.size else float("nan"),
            "rmse_axis": np.sqrt(np.nanmean((u["real_xyz"] - u["sim_xyz"]) ** 2,
                                            axis=0)).tolist(),
            "overlap": float(u["t"][-1] - u["t"][0])}


def _plots(result: CompareResult, out: Path, names: tuple[str, str] = ("sim", "real")
           ) -> list[Path]:
    """``joints.png`` and ``cartesian.png``: unaligned (left column) and aligned (right
    column) side by side, the error below each, legends under the panels."""
    import matplotlib  # deferred: only the report's figures need matplotlib (heavy)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sim_name, real_name = names
    columns = [("unaligned (delay 0)", result.series.get("unaligned")),
               (f"aligned (real shifted by {result.delay * 1e3:.2f} ms)", result.series)]
    columns = [(t, s) for t, s in columns if s]
    paths = []
    for kind in ("joints", "cartesian"):
        rows = 4 if kind == "cartesian" else 6
        fig, axes = plt.subplots(rows, len(columns), figsize=(6.5 * len(columns), 1.9 * rows + 1),
                                 sharex="col", squeeze=False, constrained_layout=True)
        for col, (title, s) in enumerate(columns):
            t = s["t"]
            if kind == "joints":
                for k in range(3):
                    ax = axes[2 * k, col]
                    ax.plot(t, np.degrees(s["sim_theta1"][:, k]), label=f"sim: {sim_name}")
                    ax.plot(t, np.degrees(s["real_theta1"][:, k]), "--",
                            label=f"real: {real_name}")
                    ax.set_ylabel(f"theta1_{k + 1} [deg]")
                    e = axes[2 * k + 1, col]
                    e.plot(t, np.degrees(s["real_theta1"][:, k] - s["sim_theta1"][:, k]), "C3",
                           label="real - sim")
                    e.set_ylabel(f"error {k + 1} [deg]")
            else:
                for k, axis in enumerate("xyz"):
                    ax = axes[k, col]
                    ax.plot(t, 1e3 * s["sim_xyz"][:, k], label=f"sim: {sim_name}")
                    ax.plot(t, 1e3 * s["real_xyz"][:, k], "--", label=f"real: {real_name}")
                    ax.set_ylabel(f"{axis} [mm]")
                e = axes[3, col]
                e.plot(t, 1e3 * np.linalg.norm(s["real_xyz"] - s["sim_xyz"], axis=1), "C3",
                       label="|real - sim|")
                e.set_ylabel("|error| [mm]")
            axes[0, col].set_title(title)
            axes[-1, col].set_xlabel("time [s, sim clock]")
            for ax in axes[:, col]:
                ax.grid(alpha=0.3)
        # the error axes of both columns on one scale: the gain of aligning is seen at a glance
        err_rows = range(1, rows, 2) if kind == "joints" else [3]
        for r in err_rows:
            lo = min(ax.get_ylim()[0] for ax in axes[r])
            hi = max(ax.get_ylim()[1] for ax in axes[r])
            for ax in axes[r]:
                ax.set_ylim(lo, hi)
        seen: dict = {}
        for ax in axes.ravel():
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                seen.setdefault(lab, h)
        fig.legend(seen.values(), seen.keys(), loc="outside lower center", ncols=4,
                   frameon=False)
        fig.suptitle("actuated angles (measured)" if kind == "joints" else
                     "platform position (forward geometry of the measured angles)")
        paths.append(out / f"{kind}.png")
        fig.savefig(paths[-1], dpi=90)
        plt.close(fig)
    return paths


def _cases_table(result: CompareResult, sim_meta, real_meta) -> str:
    a, b = _case(sim_meta, result.sim_path), _case(real_meta, result.real_path)
    keys = [k for k in ("label", "backend", "experiment", "robot", "gains", "encoders",
                        "firmware", "code revision", "log") if k in a or k in b]
    cell = lambda v: "" if v is None else html.escape(str(v))  # noqa: E731
    rows = "".join(f"<tr><th>{k}</th><td>{cell(a.get(k))}</td><td>{cell(b.get(k))}</td></tr>"
                   for k in keys)
    return f"<table><tr><th></th><th>sim</th><th>real</th></tr>{rows}</table>"


def _errors_table(result: CompareResult) -> str:
    u = _unaligned_stats(result)
    num = lambda v, scale=1.0: "" if v is None or not np.isfinite(v) else f"{v * scale:.4g}"  # noqa: E731
    deg = float(np.degrees(1.0))
    rows = ""
    for k in range(3):
        ru = result.rmse_joint_unaligned[k] if result.rmse_joint_unaligned else None
        mu = u["max_joint"][k] if u else None
        rows += (f"<tr><th>joint {k + 1} [deg]</th><td>{num(ru, deg)}</td>"
                 f"<td>{num(result.rmse_joint[k], deg)}</td><td>{num(mu, deg)}</td>"
                 f"<td>{num(result.max_joint[k], deg)}</td></tr>")
    rows += (f"<tr><th>platform [mm]</th><td>{num(result.rmse_xyz_unaligned, 1e3)}</td>"
             f"<td>{num(result.rmse_xyz, 1e3)}</td>"
             f"<td>{num(u.get('max_xyz'), 1e3)}</td><td>{num(result.max_xyz, 1e3)}</td></tr>")
    for k, axis in enumerate("xyz"):
        ru = u["rmse_axis"][k] if u else None
        rows += (f"<tr><th>platform {axis} [mm]</th><td>{num(ru, 1e3)}</td>"
                 f"<td>{num(result.rmse_axis[k], 1e3)}</td><td></td><td></td></tr>")
    over = f"{u['overlap']:.2f} s" if u else "n/a"
    return ("<table><tr><th></th><th>RMSE unaligned</th><th>RMSE aligned</th>"
            "<th>max |error| unaligned</th><th>max |error| aligned</th></tr>"
            f"{rows}</table><p>Compared over {over} unaligned, {result.overlap:.2f} s "
            "aligned (the overlap of the two logs).</p>")


def write_report(result: CompareResult, out, *, title: str = "falcon-twin compare",
                 sim_meta: dict | None = None, real_meta: dict | None = None) -> Path:
    """Writes ``joints.png``, ``cartesian.png``, ``compare.json`` and the one-page
    ``report.html`` (images embedded) into folder ``out``; returns the report's path.
    The page names both runs (label, backend, gains, encoders, robot, from the logs'
    metadata ``sim_meta`` / ``real_meta``) and shows the errors unaligned and aligned side by
    side, in a table and in the plots."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    names = _names(result, sim_meta, real_meta)
    pngs = _plots(result, out, names)
    write_json(out / "compare.json",
               {**result.to_dict(), "sim_case": _case(sim_meta, result.sim_path),
                "real_case": _case(real_meta, result.real_path),
                "unaligned": _unaligned_stats(result)})
    conf = ("" if result.confidence is None else
            f" (confidence {result.confidence:.0%}, velocity check "
            f"{result.delay_estimate['velocity_delay_s'] * 1e3:.2f} ms)")
    warn = "".join(f"<p class=warn><b>warning</b>: {html.escape(w)}</p>"
                   for w in result.warnings)
    pipe = ("" if result.pipeline_delay is None else
            f"<p>Pipeline delay of real relative to sim (measurement sampled to its command "
            f"acting on the plant; {html.escape(result.pipeline_method)}): "
            f"<b>{result.pipeline_delay * 1e3:.2f} ms</b> (confidence "
            f"{result.pipeline_confidence:.0%}; sim "
            f"{result.pipeline['sim']['delay_s'] * 1e3:.2f} ms, real "
            f"{result.pipeline['real']['delay_s'] * 1e3:.2f} ms).</p>\n")
    imgs = "".join(
        f'<figure><img alt="{p.stem}" src="data:image/png;base64,'
        f'{base64.b64encode(p.read_bytes()).decode()}" style="max-width:100%">'
        f"<figcaption>{p.name}</figcaption></figure>" for p in pngs)
    page = f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:1.5em;max-width:75em}}
td,th{{border:1px solid #aaa;padding:2px 8px;text-align:left}}table{{border-collapse:collapse}}
td{{font-variant-numeric:tabular-nums}} .warn{{color:#a40}}</style></head>
<body><h1>{html.escape(title)}</h1>
<h2>{html.escape(names[0])} (sim) against {html.escape(names[1])} (real)</h2>
{_cases_table(result, sim_meta, real_meta)}
{pipe}<p>Positions' lag of real behind sim (normalised cross-correlation of the platform
positions over the overlap of motion; clock: {result.clock}; used to align):
<b>{result.delay * 1e3:.2f} ms</b>{conf}.</p>
{warn}
<h2>Errors, unaligned and aligned</h2>
{_errors_table(result)}
{imgs}
</body></html>
"""
    path = out / "report.html"
    path.write_text(page, encoding="utf-8")
    return path

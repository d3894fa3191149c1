"""Design the joint-velocity PI loops from the linear joint model and check them in simulation.

For each joint, :func:`falcon_twin.control.design.design_pid` linearises the joint about the
workspace centre (``M_ii`` of eq 40, ``c_d``, motor ``k_t``, ``R_m``, back-EMF, cable ratio) and
picks PI gains for the stated phase and gain margins. The predicted closed-loop step response
(python-control) is then compared with a simulated one: the robot holds the home pose under the
designed velocity loops with gravity feed-forward, and one joint receives a velocity step while
the others keep zero velocity. Reported: margins, crossover, rise and settling times and
overshoot, predicted and simulated.
"""

from __future__ import annotations

from pathlib import Path

import control as ct
import numpy as np

from falcon_twin.backends.base import BackendError
from falcon_twin.control import VelocityController, VelocityEstimator, VelocityLoop, run
from falcon_twin.control.design import SETTLING_BAND, PIDesign, design_pid
from falcon_twin.experiments.common import (
    encoder_mode,
    failed,
    make_backend,
    run_outcome,
    with_encoders,
)
from falcon_twin.experiments.results import results_dir, write_index, write_json
from falcon_twin.params import FalconParams

__all__ = ["simulate_step", "run_experiment", "format_report"]

SETTLE = 0.4  # s at zero velocity before the step
STEP = 1.0  # rad/s
DURATION = 0.3  # s after the step


def _loop(params: FalconParams, designs: list[PIDesign], dt: float) -> VelocityLoop:
    jm = designs[0].model
    est = VelocityEstimator(params, dt, window=jm.window, tau=jm.tau_filter)
    return VelocityLoop(params, dt, kp=[d.kp for d in designs], ki=[d.ki for d in designs],
                        kd=0.0, estimator=est, back_emf_feedforward=jm.feedforward > 0)


def simulate_step(
    params: FalconParams,
    designs: list[PIDesign],
    joint: int,
    *,
    step: float = STEP,
    backend: str = "sim",
    port: str | None = None,
    **backend_options,
) -> dict:
    """Velocity step of ``step`` rad/s on ``joint`` after ``SETTLE`` s; returns the time from
    the step, the estimated and (on a simulator) true velocity of that joint."""
    dt = designs[0].model.dt

    def reference(t: float) -> np.ndarray:
        w = np.zeros(3)
        if SETTLE <= t < SETTLE + DURATION:
            w[joint] = step
        return w

    ctrl = VelocityController(params, dt, reference, loop=_loop(params, designs, dt))
    try:
        with make_backend(params, backend, port=port, control_period=dt,
                          **backend_options) as robot:
            mode = encoder_mode(robot)
            log = run(robot, ctrl, SETTLE + DURATION)
    except (BackendError, RuntimeError) as exc:  # diverged plant, lost link
        return {"outcome": failed(f"the backend failed: {exc}")}
    t = log["time"] - log["time"][0]
    sel = t >= SETTLE - 1e-9
    outcome = run_outcome(log, ctrl.safety, divergence_limit=None)
    if outcome["status"] == "ok" and np.count_nonzero(sel) < 4:
        outcome = failed("the run ended before the step", float(t[-1]))
    out = {"t": t[sel] - SETTLE, "w_est": log["theta1_dot_est"][sel, joint],
           "outcome": outcome, "encoder_mode": mode}
    if "true_theta1_dot" in log:
        out["w_true"] = log["true_theta1_dot"][sel, joint]
    return out


def _info(t, y, yfinal) -> dict:
    i = ct.step_info(y, T=t, yfinal=yfinal, SettlingTimeThreshold=SETTLING_BAND)
    return {"rise_time_s": i["RiseTime"], "settling_time_s": i["SettlingTime"],
            "overshoot_percent": i["Overshoot"]}


def run_experiment(
    params: FalconParams,
    out: str | Path | None = None,
    *,
    phase_margin: float = 60.0,
    gain_margin: float = 10.0,
    backend: str = "sim",
    port: str | None = None,
    plot: bool = True,
    joints=(0, 1, 2),
    encoders: str = "quadrature",
    mass_model: str = "realistic",
) -> dict:
    """Design, predict, simulate; writes ``metrics.json``, ``steps.npz`` and
    ``step_responses.png`` into ``out`` (default ``results/design_pid``). ``encoders``:
    ``"quadrature"`` (default; see :func:`~falcon_twin.experiments.common.quadrature_encoders`)
    or ``"preset"``; ``mass_model`` of the simulated robot (``"lumped"`` has no dry friction
    and matches the linear model's assumptions)."""
    folder = results_dir(out, "design_pid")
    params = with_encoders(params, encoders, backend)
    designs = design_pid(params, phase_margin=phase_margin, gain_margin=gain_margin)
    rows, curves, arrays = [], [], {}
    for j in joints:
        d = designs[j]
        t_pred, w_pred, _ = d.step_response(DURATION, STEP)
        sim = simulate_step(params, designs, j, backend=backend, port=port,
                            **({"mass_model": mass_model} if backend == "sim" else {}))
        if sim["outcome"]["status"] == "failed":  # no step figures as if it had succeeded
            rows.append({"joint": j + 1, "gains": {"kp": d.kp, "ki": d.ki, "kd": d.kd},
                         **sim["outcome"]})
            continue
        y_sim = sim.get("w_true", sim["w_est"])
        row = {
            "status": "ok", "encoder_mode": sim["encoder_mode"],
            "joint": j + 1,
            "model": {"inertia_kg_m2": d.model.inertia, "damping_N_m_s": d.model.damping,
                      "gain_rad_s_per_duty": d.model.gain,
                      "time_constant_s": d.model.time_constant},
            "gains": {"kp": d.kp, "ki": d.ki, "kd": d.kd},
            "margins": {"gain_margin_db": d.gain_margin_db,
                        "phase_margin_deg": d.phase_margin_deg,
                        "crossover_rad_s": d.crossover},
            "predicted": {"rise_time_s": d.rise_time, "settling_time_s": d.settling_time,
                          "overshoot_percent": d.overshoot},
            "simulated": _info(sim["t"], y_sim, STEP),
        }
        n = min(len(t_pred), len(sim["t"]))
        row["rms_difference_rad_s"] = float(np.sqrt(np.mean((w_pred[:n] - y_sim[:n]) ** 2)))
        rows.append(row)
        curve = {"label": f"joint {j + 1}: kp={d.kp:.3g}, ki={d.ki:.3g} "
                          f"(GM {d.gain_margin_db:.1f} dB, PM {d.phase_margin_deg:.0f} deg)",
                 "t_pred": t_pred, "y_pred": w_pred, "t_sim": sim["t"], "y_sim": sim["w_est"],
                 "reference": STEP}
        if "w_true" in sim:
            curve["y_true"] = sim["w_true"]
        curves.append(curve)
        arrays.update({f"joint{j + 1}_t_pred": t_pred, f"joint{j + 1}_w_pred": w_pred,
                       f"joint{j + 1}_t_sim": sim["t"], f"joint{j + 1}_w_est": sim["w_est"]})
        if "w_true" in sim:
            arrays[f"joint{j + 1}_w_true"] = sim["w_true"]
    failures = [r for r in rows if r["status"] == "failed"]
    np.savez_compressed(folder / "steps.npz", **arrays)
    metrics = {
        "params": params.name, "backend": backend, "mass_model": mass_model,
        "encoders": encoders,
        "targets": {"phase_margin_deg": phase_margin, "gain_margin_db": gain_margin},
        "step_rad_s": STEP, "settling_band": SETTLING_BAND, "control_period_s": designs[0].model.dt,
        "estimator": {"window": designs[0].model.window,
                      "tau_filter_s": designs[0].model.tau_filter},
        "neglected_by_the_linear_model": [
            "coupling between joints (off-diagonal M)", "gravity variation",
            "dry friction", "current limit", "encoder quantisation"],
        "joints": rows,
        "status": "failed" if failures else "ok",
    }
    if plot and curves:
        from falcon_twin.plots.control import plot_step_responses  # deferred: matplotlib

        plot_step_responses(curves, folder / "step_responses.png")
        metrics["plots"] = ["step_responses.png"]
    write_json(folder / "metrics.json", metrics)
    write_index(folder, title=f"design-pid ({params.name}, {backend}): PI per joint, "
                              "predicted and simulated steps", metrics=metrics,
                tables={"joints": rows}, plots=metrics.get("plots", []))
    metrics["folder"] = str(folder)
    return metrics


def format_report(metrics: dict) -> str:
    t = metrics["targets"]
    lines = [f"design-pid ({metrics['params']}): PI per joint for PM {t['phase_margin_deg']:g} "
             f"deg, GM >= {t['gain_margin_db']:g} dB; {metrics['step_rad_s']:g} rad/s step",
             f"  {'joint':<6}{'kp':>9}{'ki':>8}{'GM dB':>7}{'PM':>6}{'wc':>7}   "
             f"{'rise ms pred/sim':>17} {'settle ms pred/sim':>19} {'overshoot % pred/sim':>21}"]
    for r in metrics["joints"]:
        if r["status"] == "failed":
            when = "" if r.get("time_s") is None else f" at t = {r['time_s']:.3f} s"
            lines.append(f"  {r['joint']:<6}FAILED{when}: {r['reason']}")
            continue
        p, s, g, m = r["predicted"], r["simulated"], r["gains"], r["margins"]
        lines.append(
            f"  {r['joint']:<6}{g['kp']:9.4f}{g['ki']:8.3f}{m['gain_margin_db']:7.1f}"
            f"{m['phase_margin_deg']:6.1f}{m['crossover_rad_s']:7.1f}   "
            f"{p['rise_time_s'] * 1e3:8.1f}/{s['rise_time_s'] * 1e3:<8.1f} "
            f"{p['settling_time_s'] * 1e3:9.1f}/{s['settling_time_s'] * 1e3:<9.1f} "
            f"{p['overshoot_percent']:10.1f}/{s['overshoot_percent']:<10.1f}")
    if "folder" in metrics:
        lines.append(f"  plots and data in {metrics['folder']}/ (step_responses.png)")
    return "\n".join(lines)

"""Validate the analytic dynamic model (eqs 39-42, ERRATA) against the MuJoCo model.

The robot is excited at torque level: the plant core (:class:`falcon_twin.plant.Plant`) is
stepped one physics step at a time with the exact PWM duty from
:func:`falcon_twin.control.drive.torque_to_duty` (its ideal PWM stage), not through
:class:`~falcon_twin.backends.sim.SimBackend`, because the experiment needs the exact torques
the motors applied (``qfrc_actuator`` at the motor joints, which includes the back-EMF) and the
exact accelerations (``qacc`` of ``mj_forward`` at each recorded state). The command is a
multi-sine (six frequencies 0.7-8.9 Hz, random phases from ``seed``) on top of a constant
gravity hold and a weak joint PD about the home pose that keeps the motion small and away from
the joint stops. Along the simulated trajectory the analytic torques
``tau = M theta_ddot + C theta_dot + G`` (eq 39) are compared with the applied ones.

* Lumped MJCF (``mass_model="lumped"``, thesis 3.4 exactly): the relative RMS error must stay
  below 1 %. What remains comes from the soft loop-closure constraints (their ``solref`` is
  2 x timestep) and shrinks in proportion to the timestep; ``timestep_convergence`` shows it.
* Realistic MJCF: the difference is reported, not judged. The terms the thesis's model
  neglects, isolated one after the other by variants of the realistic model, are the motors'
  dry friction, the knee (adapter) masses, and what is left: the rods' rotational inertia and
  the rod mass carried at the knee offset ``2d`` rather than lumped at the knee and platform.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from falcon_twin import dynamics, kinematics
from falcon_twin.control import drive
from falcon_twin.experiments.results import results_dir, write_index, write_json
from falcon_twin.params import FalconParams
from falcon_twin.plant import DivergenceError, Plant

__all__ = ["BOUND", "Excitation", "excite", "compare", "run"]

#: relative RMS bound on the lumped model (issue 4)
BOUND = 0.01
#: kg, a knee mass small enough to remove the term (the builder needs a positive mass)
NEGLIGIBLE_MASS = 1e-7
FREQUENCIES = (0.7, 1.3, 2.1, 3.4, 5.5, 8.9)  # Hz, multi-sine components


@dataclass
class Excitation:
    """One simulated excitation, arrays ``(n, 3)`` per recorded state (SI)."""

    time: np.ndarray
    theta1: np.ndarray
    theta1_dot: np.ndarray
    theta1_ddot: np.ndarray  # qacc of mj_forward at the state
    tau_applied: np.ndarray  # qfrc_actuator at the motor joints
    platform_xyz: np.ndarray
    limit_rows: int  # largest number of active joint-limit constraints seen (should be 0)


def excite(
    params: FalconParams,
    mass_model: str = "lumped",
    *,
    duration: float = 3.0,
    timestep: float = 1e-3,
    amplitude: float = 0.2,
    seed: int = 0,
    knee_mass: float | None = None,
) -> Excitation:
    """Simulate ``duration`` s of multi-sine excitation; ``amplitude`` is the multi-sine's
    total peak as a fraction of the driver's torque limit."""
    if not duration > 0:
        raise ValueError(f"duration must be positive, got {duration!r}")
    if not 0 < amplitude <= 1:
        raise ValueError(f"amplitude must lie in (0, 1], got {amplitude!r}")
    # the exact duty (no PWM quantisation): the torques are read back from MuJoCo anyway
    plant = Plant(params, mass_model=mass_model, timestep=timestep, pwm="ideal",
                  model_kwargs={"knee_mass": knee_mass})
    m, d, idx = plant.model, plant.data, plant.index
    th0 = plant.home_theta1.copy()
    g_hold = dynamics.gravity(params, xyz=d.xpos[idx.platform_body])  # eq 42 at home
    rng = np.random.default_rng(seed)
    freqs = np.asarray(FREQUENCIES)
    phase = rng.uniform(0.0, 2 * np.pi, (3, len(freqs)))
    amp = amplitude * drive.torque_limit(params) / len(freqs)
    kp, kd = 2.0, 0.02  # N m/rad, N m s/rad: keeps the excursion at a few degrees
    n = int(round(duration / timestep))
    rec = np.empty((n, 16))
    limit_rows = 0
    for k in range(n):
        th = d.qpos[idx.motor_qpos]
        w = d.qvel[idx.motor_dof]
        tau = g_hold + kp * (th0 - th) - kd * w
        tau = tau + amp * np.sin(2 * np.pi * freqs * d.time + phase).sum(axis=-1)
        plant.write(drive.torque_to_duty(params, tau, w))
        mujoco.mj_forward(m, d)  # qacc and qfrc_actuator of this state under this duty
        limit_rows = max(
            limit_rows, int(np.sum(d.efc_type == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)))
        rec[k, 0] = d.time
        rec[k, 1:4] = th
        rec[k, 4:7] = w
        rec[k, 7:10] = d.qacc[idx.motor_dof]
        rec[k, 10:13] = d.qfrc_actuator[idx.motor_dof]
        rec[k, 13:16] = d.xpos[idx.platform_body]
        try:
            plant.step(1)
        except DivergenceError as exc:
            raise RuntimeError(f"the {mass_model} model: {exc}") from None
    return Excitation(rec[:, 0], rec[:, 1:4], rec[:, 4:7], rec[:, 7:10], rec[:, 10:13],
                      rec[:, 13:16], limit_rows)


def compare(params: FalconParams, ex: Excitation) -> dict:
    """Analytic torques along ``ex`` and their error against the applied torques."""
    fk = kinematics.forward(params, ex.theta1, ex.platform_xyz)
    if not np.all(fk.converged):
        raise RuntimeError("forward geometry failed along the simulated trajectory")
    tau_model = dynamics.inverse_dynamics(
        params, ex.theta1, ex.theta1_dot, ex.theta1_ddot, xyz=fk.xyz)  # eq 39
    G = dynamics.gravity(params, xyz=fk.xyz)  # eq 42
    err = tau_model - ex.tau_applied
    rms = lambda a, axis=None: np.sqrt(np.mean(a**2, axis=axis))
    return {
        "tau_model": tau_model,
        "gravity": G,
        "rel_rms_error": float(rms(err) / rms(ex.tau_applied)),
        "rel_rms_error_per_joint": rms(err, 0) / rms(ex.tau_applied, 0),
        # relative to the dynamic part (applied minus gravity): the stricter figure
        "rel_rms_error_dynamic_part": float(rms(err) / rms(ex.tau_applied - G)),
        "rms_error_Nm": float(rms(err)),
        "rms_applied_Nm": float(rms(ex.tau_applied)),
        "excursion_deg": np.degrees(np.ptp(ex.theta1, axis=0)),
        "max_speed_rad_s": float(np.abs(ex.theta1_dot).max()),
        "joint_limit_rows": ex.limit_rows,
    }


def _summary(res: dict) -> dict:
    return {k: v for k, v in res.items() if k not in ("tau_model", "gravity")}


def run(
    params: FalconParams,
    out: str | Path | None = None,
    *,
    duration: float = 3.0,
    seed: int = 0,
    convergence: bool = True,
    variants: bool = True,
    plot: bool = True,
    progress: bool = False,
) -> dict:
    """The whole experiment; writes ``metrics.json``, ``lumped.npz``, ``realistic.npz`` and
    ``torques.png`` into ``out`` (default ``results/validate_dynamics``); returns the metrics.
    ``progress``: a tqdm bar of the simulations on stderr."""
    folder = results_dir(out, "validate_dynamics")
    bar = tqdm(total=2 + 2 * convergence + 2 * variants, desc="validate-dynamics",
               unit="run", disable=not progress)

    def simulate(*args, **kwargs):  # one simulation (:func:`excite`): the bar advances
        ex = excite(*args, **kwargs)
        bar.update()
        return ex

    ex_l = simulate(params, "lumped", duration=duration, seed=seed)
    res_l = compare(params, ex_l)
    metrics: dict = {
        "params": params.name,
        "bound": BOUND,
        "method": "MuJoCo driven through ctrl; applied = qfrc_actuator, accelerations = qacc "
                  "of mj_forward at each state; model = eq 39 along the same states",
        "lumped": _summary(res_l),
    }
    metrics["lumped"]["passed"] = res_l["rel_rms_error"] < BOUND
    if convergence:
        conv = {}
        for ts in (1e-3, 5e-4):
            r = compare(params, simulate(params, "lumped", duration=duration, seed=seed,
                                         timestep=ts))
            conv[f"{ts * 1e3:g} ms"] = r["rel_rms_error"]
        metrics["lumped"]["timestep_convergence"] = conv
    ex_r = simulate(params, "realistic", duration=duration, seed=seed)
    res_r = compare(params, ex_r)
    metrics["realistic"] = _summary(res_r)
    metrics["realistic"]["neglected_terms"] = [
        "dry (Coulomb) friction of the motors",
        "knee (adapter) masses",
        "rod rotational inertia",
        "rod mass carried at the knee offset 2d instead of lumped at the knee and platform",
    ]
    if variants:
        no_fric = params.replace(coulomb_friction=0.0)
        steps = {
            "realistic": res_r["rel_rms_error"],
            "without dry friction": compare(
                no_fric, simulate(no_fric, "realistic", duration=duration, seed=seed)
            )["rel_rms_error"],
            "without dry friction and knee masses (rod inertia and offset remain)": compare(
                no_fric,
                simulate(no_fric, "realistic", duration=duration, seed=seed,
                         knee_mass=NEGLIGIBLE_MASS),
            )["rel_rms_error"],
        }
        metrics["realistic"]["decomposition_rel_rms_error"] = steps
    bar.close()
    np.savez_compressed(folder / "lumped.npz", **_arrays(ex_l, res_l))
    np.savez_compressed(folder / "realistic.npz", **_arrays(ex_r, res_r))
    if plot:
        from falcon_twin.plots.control import plot_torque_validation  # deferred: matplotlib

        plot_torque_validation(
            {"lumped": (ex_l, res_l), "realistic": (ex_r, res_r)}, folder / "torques.png")
        metrics["plots"] = ["torques.png"]
    write_json(folder / "metrics.json", metrics)
    write_index(folder, title=f"validate-dynamics ({params.name}): eq 39 against MuJoCo",
                metrics=metrics,
                tables={"models": [{"model": k, **metrics[k]} for k in ("lumped", "realistic")]},
                plots=metrics.get("plots", []))
    metrics["folder"] = str(folder)
    return metrics


def _arrays(ex: Excitation, res: dict) -> dict:
    return {
        "time": ex.time, "theta1": ex.theta1, "theta1_dot": ex.theta1_dot,
        "theta1_ddot": ex.theta1_ddot, "tau_applied": ex.tau_applied,
        "tau_model": res["tau_model"], "gravity": res["gravity"],
        "platform_xyz": ex.platform_xyz,
    }


def format_report(metrics: dict) -> str:
    lum, real = metrics["lumped"], metrics["realistic"]
    lines = [
        f"validate-dynamics ({metrics['params']}): eq 39 vs MuJoCo, relative RMS torque error",
        f"  lumped    {lum['rel_rms_error'] * 100:6.3f} %  (bound {metrics['bound'] * 100:g} %, "
        f"{'PASS' if lum['passed'] else 'FAIL'}; dynamic part "
        f"{lum['rel_rms_error_dynamic_part'] * 100:.2f} %)",
    ]
    for k, v in lum.get("timestep_convergence", {}).items():
        lines.append(f"            timestep {k}: {v * 100:.3f} %")
    lines.append(f"  realistic {real['rel_rms_error'] * 100:6.3f} %  (reported, not judged)")
    for k, v in real.get("decomposition_rel_rms_error", {}).items():
        lines.append(f"            {k}: {v * 100:.3f} %")
    lines.append("  neglected by eq 39: " + "; ".join(real["neglected_terms"]))
    if "folder" in metrics:
        lines.append(f"  results in {metrics['folder']}/")
    return "\n".join(lines)

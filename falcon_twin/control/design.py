"""Design of the per-joint velocity PID from a linear model of one joint (thesis 6.3, Fig 20).

The joint is linearised about a pose: its inertia is the diagonal entry ``M_ii`` of the mass
matrix (eq 40, rotor inertia reflected through the cable, ERRATA), its damping the reflected
viscous damping plus the back-EMF of the voltage-driven motor (thesis 5.2):

.. math::

    M_{ii} \\dot\\omega = \\frac{n k_t V}{R_m} u - b \\omega,
    \\quad b = n^2 c_d + \\frac{n^2 k_t^2}{R_m},
    \\quad P_\\omega(s) = \\frac{K}{T s + 1},
    \\quad K = \\frac{n k_t V}{R_m b}, \\quad T = \\frac{M_{ii}}{b}

with ``u`` the PWM duty. The loop is modelled in discrete time at the control period: the plant
through a zero-order hold, the angle quantised by the encoder and differentiated over
``window`` samples then low-passed (:class:`~falcon_twin.control.velocity_loop.VelocityEstimator`,
modelled without quantisation), and the PI of :class:`~falcon_twin.control.pid.PID`,
``C(z) = k_p + k_i dt / (z - 1)``. The back-EMF feed-forward of
:class:`~falcon_twin.control.velocity_loop.VelocityLoop` enters the reference path.

:func:`tune_pi` places the phase margin exactly at a crossover frequency and, among the
crossovers whose gain margin still meets the target, picks the largest integral gain.
Neglected: the coupling between joints (off-diagonal ``M``), gravity and its variation, dry
friction, the current limit, quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import control as ct
import numpy as np

from falcon_twin import dynamics, workspace
from falcon_twin.params import FalconParams

#: settling band of the reported settling times (5 %: the encoder-quantised velocity loop
#: dithers by a few percent, so a 2 % band is never entered for good on the simulator)
SETTLING_BAND = 0.05

__all__ = [
    "SETTLING_BAND",
    "JointModel", "PIDesign", "joint_model", "loop_transfer", "closed_loop", "margins",
    "tune_pi", "design_pid",
]


@dataclass(frozen=True)
class JointModel:
    """First-order velocity model of one joint and the sampled loop's pieces."""

    joint: int
    inertia: float  # kg m^2, M_ii (eq 40)
    damping: float  # N m s/rad, n^2 c_d + n^2 k_t^2 / R_m
    gain: float  # rad/s per unit duty, K
    time_constant: float  # s, T
    dt: float  # s, control period
    window: int  # samples of the velocity difference
    tau_filter: float  # s, estimator low-pass
    feedforward: float  # duty per rad/s of reference (back-EMF feed-forward)

    def plant_velocity(self) -> ct.TransferFunction:
        """``P_w(z)``: duty -> joint velocity, ZOH-sampled."""
        s = ct.tf("s")
        return ct.sample_system(self.gain / (self.time_constant * s + 1), self.dt, "zoh")

    def plant_angle(self) -> ct.TransferFunction:
        """Duty -> joint angle, ZOH-sampled."""
        s = ct.tf("s")
        return ct.sample_system(self.gain / (s * (self.time_constant * s + 1)), self.dt, "zoh")

    def estimator(self) -> ct.TransferFunction:
        """Angle -> estimated velocity: ``(1 - z^-N)/(N dt)`` then ``a / (1 - (1-a) z^-1)``,
        ``a = dt / (tau + dt)`` (Fig 20 discrete derivative, filtered)."""
        dt, n = self.dt, self.window
        diff = ct.tf(np.r_[1.0, np.zeros(n - 1), -1.0], np.r_[n * dt, np.zeros(n)], dt)
        a = dt / (self.tau_filter + dt)
        lp = ct.tf([a, 0.0], [1.0, -(1.0 - a)], dt)
        return diff * lp


def joint_model(
    params: FalconParams,
    joint: int = 0,
    *,
    xyz=None,
    dt: float = 1e-3,
    window: int = 4,
    tau_filter: float = 0.005,
    back_emf_feedforward: bool = True,
) -> JointModel:
    """The linear model of ``joint`` (0-2) at ``xyz`` (default the workspace centre)."""
    if joint not in (0, 1, 2):
        raise ValueError(f"joint must be 0, 1 or 2, got {joint!r}")
    xyz = workspace.home_position(params) if xyz is None else np.asarray(xyz, dtype=float)
    inertia = float(dynamics.mass_matrix(params, xyz=xyz)[joint, joint])  # eq 40, diagonal
    n, kt, R, V = params.cable_ratio, params.k_t, params.R_m, params.supply_voltage
    damping = dynamics.joint_damping(params) + n**2 * kt**2 / R  # c_d n^2 + back-EMF (5.2)
    gain = n * kt * V / (R * damping)  # K = n k_t V / (R b)
    ff = kt * n / V if back_emf_feedforward else 0.0
    return JointModel(joint, inertia, damping, gain, inertia / damping, dt, int(window),
                      float(tau_filter), ff)


def loop_transfer(jm: JointModel, kp: float, ki: float) -> ct.TransferFunction:
    """Open loop ``L(z) = C(z) H(z) P_theta(z)`` broken at the duty."""
    return _controller(jm, kp, ki) * jm.estimator() * jm.plant_angle()


def _controller(jm: JointModel, kp: float, ki: float) -> ct.TransferFunction:
    return ct.tf([kp, ki * jm.dt - kp], [1.0, -1.0], jm.dt)  # kp + ki dt/(z - 1)


def closed_loop(jm: JointModel, kp: float, ki: float) -> ct.StateSpace:
    """Reference -> ``[true velocity, estimated velocity]`` of the sampled loop with the PI and
    the back-EMF feed-forward (a state-space interconnection, numerically robust)."""
    K, T, dt = jm.gain, jm.time_constant, jm.dt
    A = np.array([[-1.0 / T, 0.0], [1.0, 0.0]])  # states (w, theta): T w' = K u - w
    B = np.array([[K / T], [0.0]])
    plant = ct.sample_system(ct.ss(A, B, np.eye(2), np.zeros((2, 1))), dt, "zoh")
    blocks = [
        ct.ss(plant, inputs="u", outputs=["w", "theta"], name="plant"),
        ct.ss(jm.estimator(), inputs="theta", outputs="w_est", name="estimator"),
        ct.ss(_controller(jm, kp, ki), inputs="e", outputs="u_pi", name="pi"),
        ct.ss(ct.tf([jm.feedforward], [1.0], dt), inputs="r", outputs="u_ff", name="ff"),
        ct.summing_junction(inputs=["r", "-w_est"], output="e", dt=dt),
        ct.summing_junction(inputs=["u_pi", "u_ff"], output="u", dt=dt),
    ]
    return ct.interconnect(blocks, inputs="r", outputs=["w", "w_est"])


def _step_info(t: np.ndarray, y: np.ndarray) -> dict:
    return ct.step_info(y, T=t, yfinal=1.0, SettlingTimeThreshold=SETTLING_BAND)


@dataclass(frozen=True)
class PIDesign:
    """Gains and predicted figures of one joint's velocity loop."""

    model: JointModel
    kp: float  # duty per rad/s
    ki: float  # duty per rad
    kd: float
    crossover: float  # rad/s
    gain_margin_db: float
    phase_margin_deg: float
    rise_time: float  # s (10-90 %)
    settling_time: float  # s (SETTLING_BAND)
    overshoot: float  # percent

    def step_response(self, duration: float = 0.3, amplitude: float = 1.0):
        """Predicted response ``(t, w, w_est)`` to a reference step: true and estimated
        joint velocity."""
        t = np.arange(0.0, duration, self.model.dt)
        res = ct.step_response(closed_loop(self.model, self.kp, self.ki), T=t)
        y = np.squeeze(res.outputs)
        return res.time, amplitude * y[0], amplitude * y[1]


def _frequency_grid(dt: float, points: int = 20000) -> np.ndarray:
    return np.geomspace(1e-2, np.pi / dt * (1 - 1e-9), points)


def _margins_from_response(resp: np.ndarray) -> tuple[float, float]:
    mag = np.abs(resp)
    phase = np.unwrap(np.angle(resp))
    pm = np.inf
    gc = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if gc.size:
        pm = float(np.min(np.degrees(phase[gc]) + 180.0))
    gm = np.inf
    k = np.floor((phase + np.pi) / (2 * np.pi))  # crossings of -180 deg (mod 360)
    pc = np.flatnonzero(np.diff(k) != 0)
    if pc.size:
        gm = float(np.min(-20 * np.log10(mag[pc])))
    return gm, pm


def margins(L: ct.TransferFunction, points: int = 20000) -> tuple[float, float]:
    """Gain margin (dB) and phase margin (deg) of a discrete open loop from its frequency
    response on a dense grid up to the Nyquist frequency (inf when there is no crossing)."""
    w = _frequency_grid(L.dt, points)
    return _margins_from_response(np.asarray(L(np.exp(1j * w * L.dt))).ravel())


def _pi_at(jm: JointModel, base: ct.TransferFunction, wc: float, pm_deg: float):
    z0 = np.exp(1j * wc * jm.dt)
    L0 = complex(base(z0))
    c = np.exp(1j * np.radians(pm_deg - 180.0)) / L0  # required C(z0)
    q = jm.dt / (z0 - 1.0)
    ki = c.imag / q.imag
    kp = c.real - ki * q.real
    return kp, ki


def tune_pi(
    jm: JointModel,
    *,
    phase_margin: float = 60.0,
    gain_margin: float = 10.0,
    crossovers=None,
) -> PIDesign:
    """The PI with exactly ``phase_margin`` (deg) at its crossover, a gain margin of at least
    ``gain_margin`` (dB) and, among those, the largest integral gain (best rejection of
    low-frequency load torques such as gravity and friction; Astrom and Hagglund's criterion
    for robust PI design). Raises ``ValueError`` when no crossover in the search range
    meets both."""
    if not 0 < phase_margin < 90:
        raise ValueError(f"phase_margin must lie in (0, 90) deg, got {phase_margin!r}")
    if not gain_margin > 0:
        raise ValueError(f"gain_margin must be positive (dB), got {gain_margin!r}")
    nyquist = np.pi / jm.dt
    grid = np.geomspace(1.0, 0.5 * nyquist, 120) if crossovers is None else np.asarray(crossovers)
    best = None
    zs = np.exp(1j * _frequency_grid(jm.dt) * jm.dt)
    base_tf = jm.estimator() * jm.plant_angle()
    base = np.asarray(base_tf(zs)).ravel()  # H P on the grid
    for wc in grid:
        kp, ki = _pi_at(jm, base_tf, wc, phase_margin)
        if not (kp > 0 and ki >= 0):
            continue
        gm_db, pm = _margins_from_response((kp + ki * jm.dt / (zs - 1.0)) * base)
        if gm_db >= gain_margin and abs(pm - phase_margin) < 1.0:
            L = _controller(jm, kp, ki) * base_tf
            char = np.polyadd(np.squeeze(L.den[0][0]), np.squeeze(L.num[0][0]))
            stable = np.all(np.abs(np.roots(char)) < 1.0)  # closed loop 1 + L = 0
            if stable and (best is None or ki > best[2]):
                best = (wc, kp, ki, gm_db, pm)
    if best is None:
        raise ValueError(
            f"no PI meets phase margin {phase_margin} deg and gain margin {gain_margin} dB "
            f"for joint {jm.joint + 1} (time constant {jm.time_constant:.4g} s, window "
            f"{jm.window}, filter {jm.tau_filter} s): relax the margins or the estimator"
        )
    wc, kp, ki, _, _ = best
    gm, pm, *_ = ct.stability_margins(loop_transfer(jm, kp, ki), method="frd")
    gm_db = 20 * np.log10(gm) if np.isfinite(gm) and gm > 0 else np.inf
    t = np.arange(0.0, max(20 * jm.time_constant, 0.5), jm.dt)
    res = ct.step_response(closed_loop(jm, kp, ki), T=t)
    info = _step_info(res.time, np.squeeze(res.outputs)[0])
    return PIDesign(jm, float(kp), float(ki), 0.0, float(wc), float(gm_db), float(pm),
                    float(info["RiseTime"]), float(info["SettlingTime"]),
                    float(info["Overshoot"]))


def design_pid(
    params: FalconParams,
    *,
    xyz=None,
    dt: float = 1e-3,
    window: int = 4,
    tau_filter: float = 0.005,
    phase_margin: float = 60.0,
    gain_margin: float = 10.0,
) -> list[PIDesign]:
    """One :class:`PIDesign` per joint at ``xyz`` (default the workspace centre). The derivative
    gain stays 0: the plant is first order and the encoder velocity too coarse to
    differentiate again."""
    return [
        tune_pi(joint_model(params, j, xyz=xyz, dt=dt, window=window, tau_filter=tau_filter),
                phase_margin=phase_margin, gain_margin=gain_margin)
        for j in range(3)
    ]

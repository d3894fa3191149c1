"""System identification of the drive from a run log, with ``mujoco.sysid``.

Identified (shared by the three motors, motor-side SI as in :class:`FalconParams`):

=====================  ===========================================  =====================
FalconParams field     joint-side MJCF value (falcon_twin.motor)     identified as
=====================  ===========================================  =====================
``I_m``                ``armature = I_m n^2``                        factor of the nominal
``c_d``                ``damping = c_d n^2``                         factor of the nominal
``coulomb_friction``   ``frictionloss = coulomb_friction n``         factor of the nominal
(link delay)           the commands reach the plant ``delay`` later  ms
=====================  ===========================================  =====================

``n`` is ``cable_ratio`` (ERRATA, dynamics). The data are an excitation run in PWM mode
(:mod:`falcon_twin.twin.excite`): the logged commands are replayed open-loop in the generated
MuJoCo model (``mujoco.sysid`` rollouts), and the simulated encoder readings are fitted to the
logged ones by nonlinear least squares (``mujoco.sysid.optimize``).

The model of the path from a logged command to the encoder counts:

- a row's command is the one in force during the period that ends at the row's time (how
  every backend logs, ``falcon_twin.logs``); it reaches the motors ``delay`` later, at the
  exact continuous time: a model step gets the mean of the delayed command over the step
  (:meth:`_Data.control_at`), so the cost is smooth in the delay and sub-step switch times are
  kept;
- the firmware writes the duty with Arduino's ``analogWrite``: 8-bit count ``k = round(255 u)``,
  fast PWM duty ``(k + 1) / 256`` for ``0 < k < 255`` (:func:`firmware_duty`);
- single-channel encoders with a fixed counting direction (positive-only excitation): the
  measured angle grows by ``|d theta1|`` (:func:`measured_angles`); quadrature encoders
  (``encoder_quadrature``) read ``theta1`` itself.

The initial pose is the robot at rest on its lower crank stops (``initial="stops"``: after
homing with the motors off, gravity lays the legs on them; the model is settled there with the
motors off, so it starts pressed into the stops like the robot) or the measured angles at the
start (``initial="measured"``, quadrature encoders).

The residual is, by default (``common_mode=True``), the mean of the three encoder angles. The
three motors share the identified parameters, so the common motion carries all of them, while
the differences between the legs are dominated by a mode of the parallel mechanism that grows
from tiny per-leg timing differences (a leg's duty reaching its motor one 1 ms tick after the
others, which the log cannot show): fitted leg by leg, that mode biases inertia and delay.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import mujoco
import numpy as np
from mujoco import rollout, sysid

from falcon_twin.jsonio import write_json
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.model import build, names, poses_from_theta1
from falcon_twin.params import FalconParams
from falcon_twin.plant import Plant, duty_to_pwm, pwm_duty
from falcon_twin.twin.compare import compare
from falcon_twin.twin.compare import write_report as compare_report

__all__ = ["SysidResult", "identify", "firmware_duty", "measured_angles", "simulate_log",
           "fitted_rows", "episodes", "write_report", "before_after", "rollout_loops",
           "ENCODER_SENSORS"]

ENCODER_SENSORS = tuple(f"encoder{i}" for i in names.LEGS)
_FACTORS = {"armature": "I_m", "damping": "c_d", "frictionloss": "coulomb_friction"}
_SKEWS = ("skew2_ms", "skew3_ms")


def channel_delays(pd) -> np.ndarray:
    """Delays (s) of the three motors from a parameter dict: ``delay_ms`` plus each skew."""
    d = float(pd["delay_ms"].value[0])
    return 1e-3 * np.array([d] + [d + float(pd[k].value[0]) for k in _SKEWS])


def _settled(model: mujoco.MjModel, state: np.ndarray, duration: float) -> np.ndarray:
    """``state`` after ``duration`` s with the motors off (the pose the robot rests in)."""
    n = max(1, int(round(duration / model.opt.timestep)))
    st, _ = rollout.rollout(model, mujoco.MjData(model), state[None],
                            np.zeros((1, n, model.nu)))
    return st[0, -1].copy()


def firmware_duty(command) -> np.ndarray:
    """Duty the firmware applies for a commanded duty in [-1, 1]: the host's SET_PWM
    ``k = round(255 u)`` (:func:`~falcon_twin.plant.duty_to_pwm`) through the board's
    ``analogWrite`` (:func:`~falcon_twin.plant.pwm_duty`)."""
    return pwm_duty(duty_to_pwm(command))


def measured_angles(theta1, start, quadrature: bool) -> np.ndarray:
    """What the encoders read ``(N, 3)`` for true angles ``(N, 3)``: ``theta1`` itself
    (quadrature) or ``start + cumulative |d theta1|`` (one channel, direction fixed at +1)."""
    theta1 = np.asarray(theta1, dtype=float)
    if quadrature:
        return theta1 - theta1[0] + np.asarray(start)
    steps = np.abs(np.diff(theta1, axis=0))
    return np.asarray(start) + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def episodes(log: RunLog) -> list[tuple[float, float]]:
    """The ``(start, end)`` log times to fit: ``meta["episodes"]`` of an excitation run
    (:mod:`falcon_twin.twin.excite`), else one stretch from ``meta["excitation_start"]`` (or
    the first non-zero command) to the end. Every fitted row must be a PWM command."""
    if len(log) < 10:
        raise ValueError(f"run log {log.path} has {len(log)} rows; sysid needs at least 10")
    spans = log.meta.get("episodes")
    if not spans:
        start = log.meta.get("excitation_start")
        if start is None:
            nz = np.flatnonzero(np.any(log.command != 0, axis=1))
            if nz.size == 0:
                raise ValueError(f"run log {log.path} never commands the motors")
            start = log.time[max(nz[0] - 1, 0)]
        spans = [(float(start), float(log.time[-1]))]
    mode = np.asarray(log.data["mode"])
    for a, b in spans:
        rows = (log.time >= a) & (log.time <= b)
        if rows.sum() < 10:
            raise ValueError(f"run log {log.path}: episode {a:.3f}..{b:.3f} s has fewer than "
                             f"10 rows")
        if np.any(mode[rows] != 0):
            raise ValueError(f"run log {log.path}: sysid needs PWM commands (mode 0), found "
                             f"velocity setpoints; record an excitation with "
                             f"falcon_twin.twin.excite.run_excitation")
    return [(float(a), float(b)) for a, b in spans]


class _Data:
    """One episode of the log on the model's time grid."""

    def __init__(self, log: RunLog, span: tuple[float, float], dt: float) -> None:
        a, b = span
        rows = np.flatnonzero((log.time >= a) & (log.time <= b))
        t = log.time[rows]
        self.rows = rows
        self.t0 = float(t[0])
        self.times = t
        self.measured = log.theta1[rows]
        grid = np.arange(self.t0, t[-1] + 0.5 * dt, dt)
        # the command of row k is in force on (t_{k-1}, t_k]; before the episode: row k0's
        cmd = log.command[rows]
        idx = np.clip(np.searchsorted(t, grid, side="left"), 0, len(t) - 1)
        self.grid = grid
        self.control = firmware_duty(cmd[idx])
        self.control[0] = firmware_duty(log.command[rows[0]])
        # the applied duty as a function of time, integrated: U(t) = int_{t0}^t u, piecewise
        # linear with knots at the row times (row 0's duty before t0, the last one after)
        duty = firmware_duty(cmd)
        far = 1e3
        cum = np.concatenate([np.zeros((1, 3)), np.cumsum(duty[1:] * np.diff(t)[:, None], 0)])
        self._knots = np.concatenate([[t[0] - far], t, [t[-1] + far]])
        self._cum = np.concatenate([-far * duty[:1], cum, cum[-1:] + far * duty[-1:]])

    def control_at(self, delays, dt: float, times=None) -> np.ndarray:
        """The duty of every model step ``(N_grid, 3)`` with the commands ``delays`` (s, one per
        motor) late: the mean of the delayed piecewise-constant command over the step (exact
        for switch times between the grid points, smooth in the delay). ``times``: the step
        start times (default the episode's grid)."""
        grid = self.grid if times is None else times
        out = np.empty((len(grid), 3))
        for j, d in enumerate(np.broadcast_to(np.asarray(delays, dtype=float), (3,))):
            u0 = np.interp(grid - d, self._knots, self._cum[:, j])
            u1 = np.interp(grid + dt - d, self._knots, self._cum[:, j])
            out[:, j] = (u1 - u0) / dt
        return out


def _spec(params: FalconParams, mass_model: str) -> mujoco.MjSpec:
    spec = build(params, mass_model)
    for i, sname in zip(names.LEGS, ENCODER_SENSORS, strict=True):
        spec.add_sensor(name=sname, type=mujoco.mjtSensor.mjSENS_JOINTPOS,
                        objtype=mujoco.mjtObj.mjOBJ_JOINT, objname=names.motor_joint(i))
    return spec


def _modifier(kind: str, base: float):
    def apply(spec: mujoco.MjSpec, p: sysid.Parameter) -> None:
        value = float(p.value[0]) * base
        for i in names.LEGS:
            joint = spec.joint(names.motor_joint(i))
            if kind == "damping":  # MuJoCo 4: damping is a polynomial in the velocity
                joint.damping = [value, 0.0, 0.0]
            else:
                setattr(joint, kind, value)
    return apply


@dataclass
class SysidResult:
    """Identified drive: ``params`` (FalconParams with I_m, c_d, coulomb_friction), ``delay``
    (s), the factors over the nominal, the cost before and after, and the residual RMS (rad)."""

    params: FalconParams
    nominal: FalconParams
    delay: float
    factors: dict
    rms_before: float
    rms_after: float
    initial: str
    iterations: int = 0
    extra: dict = field(default_factory=dict, repr=False)

    def summary(self) -> dict:
        return {
            "delay_ms": self.delay * 1e3,
            "I_m": self.params.I_m, "c_d": self.params.c_d,
            "coulomb_friction": self.params.coulomb_friction,
            "nominal": {"I_m": self.nominal.I_m, "c_d": self.nominal.c_d,
                        "coulomb_friction": self.nominal.coulomb_friction},
            "factors": self.factors, "residual_rms_rad": {"before": self.rms_before,
                                                          "after": self.rms_after},
            "initial": self.initial,
            "interval95_half_width": self.extra.get("interval95"),
            "episodes_fitted": self.extra.get("fitted"),
            "episodes_rejected": self.extra.get("rejected"),
            "loops": self.extra.get("loops"),
        }


class _Problem:
    def __init__(self, log: RunLog, nominal: FalconParams, mass_model: str, initial: str,
                 delay0: float, max_delay: float, identify_delay: bool = True,
                 spans: list | None = None, start: dict | None = None,
                 frozen: tuple[str, ...] = (), settle: float = 0.3,
                 max_skew: float = 0.003, common_mode: bool = False) -> None:
        if initial not in ("stops", "measured"):
            raise ValueError(f"initial must be 'stops' or 'measured', got {initial!r}")
        self.nominal = nominal
        self.spec = _spec(nominal, mass_model)
        model = self.spec.compile()
        self.dt = model.opt.timestep
        self.spans = episodes(log) if spans is None else list(spans)
        self.episodes = [_Data(log, span, self.dt) for span in self.spans]
        self.quadrature = bool(nominal.encoder_quadrature)
        states = []
        for ep in self.episodes:
            th0 = (np.full(3, nominal.theta1_range[0]) if initial == "stops"
                   else ep.measured[0])
            qpos = poses_from_theta1(model, nominal, th0[None]).qpos[0]
            state = sysid.create_initial_state(model, qpos, np.zeros(model.nv))
            if initial == "stops":  # settled: gravity presses the cranks into their stops
                state = _settled(model, state, settle)
            state[0] = ep.t0  # mjSTATE_FULLPHYSICS starts with the time
            states.append(state)
        self.initial = initial
        self.common_mode = common_mode
        n = nominal.cable_ratio
        base = {"armature": nominal.I_m * n**2, "damping": nominal.c_d * n**2,
                "frictionloss": nominal.coulomb_friction * n}
        self.params = sysid.ParameterDict()
        for kind in _FACTORS:
            self.params.add(sysid.Parameter(kind, nominal=1.0, min_value=0.2, max_value=5.0,
                                            modifier=_modifier(kind, base[kind]),
                                            frozen=kind in frozen))
            if start:
                self.params[kind].value[:] = start[kind]
        self.params.add(sysid.Parameter("delay_ms", nominal=delay0 * 1e3, min_value=0.0,
                                        max_value=max_delay * 1e3,
                                        frozen=not identify_delay))
        # The firmware writes the three duties one after another, so a tick can put one motor
        # a 1 ms slice ahead of the others: legs 2 and 3 get their own offset to leg 1's delay.
        for name in _SKEWS:
            self.params.add(sysid.Parameter(name, nominal=0.0, min_value=-max_skew * 1e3,
                                            max_value=max_skew * 1e3,
                                            frozen=not identify_delay or max_skew <= 0))
        if start:
            for name in ("delay_ms", *_SKEWS):
                self.params[name].value[:] = start[name]
        controls = [sysid.TimeSeries.from_control_names(ep.grid, ep.control, model)
                    for ep in self.episodes]
        sensors = [sysid.TimeSeries.from_names(ep.times, ep.measured, model,
                                               names=list(ENCODER_SENSORS))
                   for ep in self.episodes]
        self.ms = sysid.ModelSequences(
            "falcon", self.spec, [f"episode{k}" for k in range(len(self.episodes))], states,
            controls, sensors)
        self.scale = 1.0 / np.sqrt(sum(len(ep.times) for ep in self.episodes) * 3)
        self.residual_fn = sysid.build_residual_fn(
            models_sequences=[self.ms], custom_rollout=self._rollout,
            modify_residual=self._modify, n_threads=2)

    def _rollout(self, *, models, datas, control_signal, initial_states, param_dicts,
                 rollout_signal_mapping, rollout_state_mapping, ctrl_mapping):
        delayed = []
        for ts, pd in zip(control_signal, param_dicts, strict=True):
            ep = self._episode_of(ts)
            ctrl = ep.control_at(channel_delays(pd), self.dt, np.asarray(ts.times))
            delayed.append(sysid.TimeSeries(ts.times, ctrl, ts.signal_mapping))
        return sysid.sysid_rollout(models, datas, delayed, initial_states,
                                   rollout_signal_mapping, rollout_state_mapping, ctrl_mapping)

    def _episode_of(self, ts) -> _Data:
        """The episode a control series of the rollout belongs to (by its time grid)."""
        for ep in self.episodes:
            if abs(len(ts.times) - len(ep.grid)) <= 1 and abs(ts.times[0] - ep.grid[0]) < 1e-9:
                return ep
        raise RuntimeError(f"sysid: no episode has the control grid starting at "
                           f"{ts.times[0]!r} s ({len(ts.times)} samples)")

    def _modify(self, params, pred, measured, model, return_pred_all, state=None, **kw):
        start = measured.data[0]
        times = np.concatenate([[measured.times[0]], pred.times])
        theta = np.concatenate([pred.data[:1], pred.data])  # no motion in the first step
        seen = measured_angles(theta, start, self.quadrature)
        pred_at = np.stack([np.interp(measured.times, times, seen[:, k]) for k in range(3)], -1)
        err = pred_at - measured.data
        if self.common_mode:  # the mean over the legs (see _Problem)
            err = np.repeat(err.mean(axis=1, keepdims=True), 3, axis=1)
        res = (err * self.scale).ravel()
        out = sysid.TimeSeries(measured.times, pred_at, measured.signal_mapping)
        return res, out, measured

    def episode_rms(self, x) -> np.ndarray:
        """RMS (rad) of the fit residual of every episode at parameter vector ``x``."""
        p = self.params.copy()
        p.update_from_vector(np.asarray(x, dtype=float))
        values = {k: float(p[k].value[0]) for k in _FACTORS}
        preds = self.rollout_angles(values, float(p["delay_ms"].value[0]) * 1e-3,
                                    [float(p[k].value[0]) * 1e-3 for k in _SKEWS])
        return np.array([np.sqrt(np.mean((pr - ep.measured) ** 2))
                         for pr, ep in zip(preds, self.episodes, strict=True)])

    def rms(self, x) -> float:
        res, _, _ = self.residual_fn(np.asarray(x, dtype=float), self.params.copy())
        r = np.concatenate(res)
        return float(np.sqrt(np.sum(r**2)))  # scale makes this the RMS over rows and joints

    def rollout_angles(self, factors: dict, delay: float, skew=(0.0, 0.0)) -> list:
        """Predicted encoder angles ``(N_e, 3)`` of every episode at its rows (``skew``: s,
        legs 2 and 3 later than leg 1)."""
        p = self.params.copy()
        for k, v in factors.items():
            p[k].value[:] = v
        p["delay_ms"].value[:] = delay * 1e3
        for k, v in zip(_SKEWS, skew, strict=True):
            p[k].value[:] = v * 1e3
        _, preds, _ = self.residual_fn(p.as_vector(), p, return_pred_all=True)
        return [p[0].data for p in preds]  # one list per episode


def identify(log: RunLog, *, params: FalconParams | None = None, mass_model: str | None = None,
             initial: str = "stops", max_iters: int = 30, delay0: float | None = None,
             max_delay: float = 0.04, verbose: bool = False, reject_outliers: bool = True,
             reject_factor: float = 3.0, common_mode: bool = True,
             max_skew: float = 0.003, output: TextIO | None = None) -> SysidResult:
    """Identifies rotor inertia, viscous damping, dry friction and the link delay from an
    excitation log (see the module docstring). ``params`` is the nominal robot (default: the
    log's); the result's ``params`` is it with ``I_m``, ``c_d`` and ``coulomb_friction``
    replaced. ``common_mode`` fits the mean of the three encoder angles (module docstring);
    otherwise every leg, with legs 2 and 3 allowed ``max_skew`` s of extra delay. ``output``:
    the stream the optimiser's per-iteration lines (``iter: ...``) go to (default: stdout, as
    :func:`mujoco.minimize.least_squares` prints them)."""
    nominal = params if params is not None else log.params
    mass_model = mass_model or log.meta.get("mass_model", "realistic")
    # Stage 1: dry friction and delay only (the dominant, well-conditioned pair), inertia and
    # damping at their nominal values; stage 2: all four from there. Fitting all four at once
    # from the nominal point can slide along the inertia-damping-delay valley.
    spans = episodes(log)
    opts = dict(common_mode=common_mode, max_skew=0.0 if common_mode else max_skew)
    rejected: list = []
    if reject_outliers and len(spans) >= 4:
        # An episode the model cannot follow even roughly (a leg left resting away from its
        # stop, so the episode does not start at the assumed pose) is dropped before fitting.
        probe = _Problem(log, nominal, mass_model, initial, delay0 or 0.0, max_delay)
        per = probe.episode_rms(probe.params.as_vector())
        keep = per <= reject_factor * np.median(per)
        rejected = [sp for sp, ok in zip(spans, keep, strict=True) if not ok]
        spans = [sp for sp, ok in zip(spans, keep, strict=True) if ok]
    stage1 = _Problem(log, nominal, mass_model, initial, delay0 or 0.0, max_delay,
                      frozen=("armature", "damping"), spans=spans, **opts)
    rms0 = stage1.rms(stage1.params.as_vector())
    if delay0 is None:  # start at the best delay of a coarse scan (nominal drive)
        scan = np.arange(0.0, max_delay * 1e3 + 1e-9, 2.0)
        cost = [stage1.rms(_vector(stage1, delay_ms=d)) for d in scan]
        stage1.params["delay_ms"].value[:] = scan[int(np.argmin(cost))]
    opt1, _ = _fit(stage1, max(3, max_iters // 2), verbose, output)
    start = {k: float(opt1[k].value[0]) for k in (*_FACTORS, "delay_ms", *_SKEWS)}
    prob = _Problem(log, nominal, mass_model, initial, delay0 or 0.0, max_delay, start=start,
                    spans=spans, **opts)
    opt, result = _fit(prob, max_iters, verbose, output)
    if reject_outliers and len(prob.episodes) >= 4:
        # An episode the model cannot follow (a leg left resting away from its stop, so the
        # next start is not the assumed pose) is dropped once and the fit repeated.
        per = prob.episode_rms(opt.as_vector())
        keep = per <= reject_factor * np.median(per)
        if not keep.all():
            rejected += [prob.spans[k] for k in np.flatnonzero(~keep)]
            start = {k: float(opt[k].value[0]) for k in (*_FACTORS, "delay_ms", *_SKEWS)}
            prob = _Problem(log, nominal, mass_model, initial, delay0 or 0.0, max_delay,
                            spans=[sp for sp, ok in zip(prob.spans, keep, strict=True) if ok],
                            start=start, **opts)
            rms0 = prob.rms(_vector(prob, armature=1.0, damping=1.0, frictionloss=1.0,
                                    delay_ms=(delay0 or 0.0) * 1e3, skew2_ms=0.0, skew3_ms=0.0))
            # starts near the optimum
            opt, result = _fit(prob, max(3, max_iters // 2), verbose, output)
    factors = {k: float(opt[k].value[0]) for k in _FACTORS}
    delays = channel_delays(opt)
    delay = float(np.mean(delays))  # the link delay: the mean over the three motors
    identified = nominal.replace(**{field_: getattr(nominal, field_) * factors[k]
                                    for k, field_ in _FACTORS.items()},
                                 name=f"{nominal.name}-identified")
    res, _, _ = prob.residual_fn(opt.as_vector(), opt.copy())
    rms1 = float(np.sqrt(np.sum(np.concatenate(res) ** 2)))
    loops = rollout_loops(prob, identified, delays, mass_model)
    if loops["projected_steps"]:
        warnings.warn(f"sysid: the identified model's rollouts open a loop by up to "
                      f"{loops['loop_misfit_max_m']:.2g} m at {loops['projected_steps']} "
                      f"steps, past the plant's projection gate: the simulator steps "
                      f"differently there from the fit", RuntimeWarning, stacklevel=2)
    # 95 % half-widths from the Jacobian at the optimum (white-noise assumption: the
    # residuals here are correlated in time, so these are lower bounds)
    _, half = sysid.calculate_intervals(res, result.jac)
    names_ = [k for k in (*_FACTORS, "delay_ms", *_SKEWS) if not opt[k].frozen]
    intervals = {k: float(v) for k, v in zip(names_, np.atleast_1d(half), strict=False)}
    return SysidResult(identified, nominal, delay, factors, rms0, rms1, initial,
                       iterations=len(result.extras.get("objective", [])),
                       extra={"problem": prob, "opt_params": opt, "opt_result": result,
                              "rejected": rejected, "fitted": prob.spans,
                              "interval95": intervals, "loops": loops,
                              "channel_delays": [float(d) for d in delays]})


def rollout_loops(prob: _Problem, params: FalconParams, delays, mass_model: str) -> dict:
    """Every episode of ``prob`` rolled out in the model of ``params`` with the per-motor
    ``delays`` (s), as the fit rolls it out (plain MuJoCo, ``mujoco.rollout``), and every step
    checked against the plant's loop projection (:meth:`Plant.loop_check`): the simulator
    projects the loops closed where their misfit passes its gate, the rollouts do not, so a
    fit whose rollouts pass it was made on a model the simulator does not step. Returns the
    steps checked, the largest misfit (m) and the steps the plant would have projected."""
    model = _spec(params, mass_model).compile()
    data = mujoco.MjData(model)
    plant = Plant(params, mass_model=mass_model, model=model, data=mujoco.MjData(model))
    worst, projected, n = 0.0, 0, 0
    for k, ep in enumerate(prob.episodes):
        state = prob.ms.measured_rollout[k].initial_state
        st, _ = rollout.rollout(model, data, state[None], ep.control_at(delays, prob.dt)[None, :-1])
        for q in st[0][:, 1:1 + model.nq]:  # mjSTATE_FULLPHYSICS: time, then qpos
            plant.data.qpos[:] = q
            misfit, crossed = plant.loop_check()
            worst = max(worst, misfit)
            projected += crossed
            n += 1
    return {"steps": n, "loop_misfit_max_m": worst, "projected_steps": projected,
            "gate_m": plant.loop_gate, "stop_gate_m": plant.loop_stop_gate}


def _vector(prob: _Problem, **values) -> np.ndarray:
    """The free-parameter vector of ``prob`` with ``values`` set (the rest as they are)."""
    p = prob.params.copy()
    for k, v in values.items():
        p[k].value[:] = v
    return p.as_vector()


def _fit(prob: _Problem, max_iters: int, verbose: bool, output: TextIO | None = None):
    root = logging.getLogger()
    level = root.level
    if not verbose:
        root.setLevel(logging.WARNING)
    try:
        return sysid.optimize(initial_params=prob.params, residual_fn=prob.residual_fn,
                              optimizer="mujoco", verbose=verbose, max_iters=max_iters,
                              output=output)
    finally:
        root.setLevel(level)


def simulate_log(log: RunLog, params: FalconParams, delay: float, path, *,
                 initial: str = "stops", mass_model: str | None = None,
                 skew=(0.0, 0.0)) -> RunLog:
    """Replays ``log``'s episodes open-loop in the model of ``params`` with the commands
    ``delay`` s late (legs 2 and 3 ``skew`` s later still) and writes what its encoders would
    read as a run log (backend ``"sim-replay"``, the fitted rows only) for
    :func:`falcon_twin.twin.compare.compare`."""
    mass_model = mass_model or log.meta.get("mass_model", "realistic")
    prob = _Problem(log, params, mass_model, initial, delay, max(delay, 1e-3) * 2 + 0.01)
    preds = prob.rollout_angles({k: 1.0 for k in _FACTORS}, delay, skew)
    with RunLogWriter(path, params, backend="sim-replay", source_log=str(log.path),
                      delay=delay, episodes=log.meta.get("episodes")) as out:
        for ep, pred in zip(prob.episodes, preds, strict=True):
            true = _true_angles(prob, ep, delay)
            for j, k in enumerate(ep.rows):
                out.append(time=log.time[k], mode="pwm", command=log.command[k],
                           counts=np.zeros(3), theta1=pred[j], theta1_dot=np.zeros(3),
                           theta1_true=true[j])
    return RunLog.load(path)


def fitted_rows(log: RunLog, path) -> RunLog:
    """The rows of ``log`` that sysid fits (its episodes), as a run log at ``path``."""
    keep = np.zeros(len(log), dtype=bool)
    for a, b in episodes(log):
        keep |= (log.time >= a) & (log.time <= b)
    with RunLogWriter(path, log.params, backend=log.backend, source_log=str(log.path),
                      episodes=log.meta.get("episodes")) as out:
        for k in np.flatnonzero(keep):
            out.append(time=log.time[k], mode="pwm", command=log.command[k],
                       counts=log.counts[k], theta1=log.theta1[k],
                       theta1_dot=log.theta1_dot[k], xyz_true=log.xyz_true[k],
                       theta1_true=log.theta1_true[k], status=int(log.data["status"][k]))
    return RunLog.load(path)


def _true_angles(prob: _Problem, ep: _Data, delay: float) -> np.ndarray:
    model = prob.ms.gt_model
    data = mujoco.MjData(model)
    ctrl = ep.control_at(delay, prob.dt)
    k = prob.episodes.index(ep)
    state = prob.ms.measured_rollout[k].initial_state
    st, _ = rollout.rollout(model, data, state[None], ctrl[None, :-1])
    st = st[0]
    qadr = np.array([model.joint(names.motor_joint(i)).qposadr[0] for i in names.LEGS])
    th = st[:, 1 + qadr]
    times = np.concatenate([[ep.t0], st[:, 0]])
    th = np.concatenate([th[:1], th])
    return np.stack([np.interp(ep.times, times, th[:, j]) for j in range(3)], -1)


def before_after(log: RunLog, result: SysidResult, out) -> dict:
    """Replays the episodes open-loop with the nominal drive (no delay) and with the
    identified one, and compares both with the log (:mod:`falcon_twin.twin.compare`);
    writes ``sim_before.csv``, ``sim_after.csv``, ``real_fitted.csv`` and the two compare
    reports into ``out``. Returns the RMSE (deg, mean over the joints) before and after."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spans = result.extra.get("fitted")
    sub = _restricted(log, spans)
    real = fitted_rows(sub, out / "real_fitted.csv")
    before = simulate_log(sub, result.nominal, 0.0, out / "sim_before.csv",
                          initial=result.initial)
    ch = result.extra.get("channel_delays") or [result.delay] * 3
    after = simulate_log(sub, result.params, ch[0], out / "sim_after.csv",
                         initial=result.initial, skew=(ch[1] - ch[0], ch[2] - ch[0]))
    rmse = {}
    for name, sim in (("before", before), ("after", after)):
        c = compare(sim, real, max_delay=0.04)
        compare_report(c, out / f"compare_{name}", title=f"sysid: replay {name} "
                       f"identification vs log", sim_meta=sim.meta, real_meta=log.meta)
        rmse[name] = float(np.degrees(np.mean(c.rmse_joint)))
    return {"rmse_before_deg": rmse["before"], "rmse_after_deg": rmse["after"],
            "improvement": rmse["before"] / max(rmse["after"], 1e-12)}


def _restricted(log: RunLog, spans) -> RunLog:
    if not spans:
        return log
    meta = dict(log.meta, episodes=[list(s) for s in spans])
    return RunLog(log.path, meta, log.params, log.data)


def write_report(result: SysidResult, out, *, truth: dict | None = None,
                 comparison: dict | None = None) -> Path:
    """Writes ``identified.toml`` (FalconParams), ``sysid.json``, ``report.md`` and
    ``mujoco_sysid/`` (``mujoco.sysid.save_results``: parameter files, confidence data, the
    identified MJCF)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result.params.save(out / "identified.toml")
    prob = result.extra.get("problem")
    if prob is not None:  # mujoco.sysid's own record: parameters (yaml), intervals, the MJCF
        sysid.save_results(out / "mujoco_sysid", [prob.ms], prob.params,
                           result.extra["opt_params"], result.extra["opt_result"],
                           prob.residual_fn)
    summary = result.summary()
    if truth:
        summary["truth"] = truth
    if comparison:
        summary["comparison"] = comparison
    write_json(out / "sysid.json", summary)
    lines = ["# falcon-twin sysid", "",
             "| parameter | nominal | identified | factor |", "|---|---|---|---|"]
    for kind, field_ in _FACTORS.items():
        lines.append(f"| {field_} | {getattr(result.nominal, field_):.4g} | "
                     f"{getattr(result.params, field_):.4g} | {result.factors[kind]:.3f} |")
    lines += [f"| link delay | - | {result.delay * 1e3:.2f} ms | |", "",
              f"Residual RMS of the encoder angles: {result.rms_before * 1e3:.3f} mrad at the "
              f"nominal parameters, {result.rms_after * 1e3:.3f} mrad identified.", ""]
    if comparison:
        lines += [f"Open-loop replay of the fitted episodes against the log (compare, mean "
                  f"joint RMSE): {comparison['rmse_before_deg']:.3f} deg with the nominal drive, "
                  f"{comparison['rmse_after_deg']:.3f} deg identified "
                  f"({comparison['improvement']:.1f}x smaller); reports in compare_before/ "
                  f"and compare_after/.", ""]
    loops = result.extra.get("loops")
    if loops:
        verdict = ("no step passes it" if not loops["projected_steps"] else
                   f"{loops['projected_steps']} steps pass it, where the simulator, which "
                   f"projects, steps differently from the fit")
        lines += [f"Loops in the identified model's rollouts ({loops['steps']} steps): largest "
                  f"misfit {loops['loop_misfit_max_m']:.2g} m; the plant projects above "
                  f"{loops['gate_m']:.0e} m ({loops['stop_gate_m']:.0e} m at a stop): "
                  f"{verdict}.", ""]
    rejected = result.extra.get("rejected")
    if rejected:
        lines += [f"Episodes left out (fit residual over 3x the median): "
                  f"{', '.join(f'{a:.2f}-{b:.2f} s' for a, b in rejected)}.", ""]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


"""Which MuJoCo settings hold the Falcon's loops under stop impacts, and at what cost?

Research for issue 15, part 3 (docs/model.md, "Constraint settings"): the loops should hold
(largest misfit < 1e-5 m, platform within 1e-4 m of ``kinematics.forward``) in unpowered drops
from random usable poses and under open-loop random PWM (+-15 % duty redrawn every 50 ms) at the
1 ms step. For each variant of the model's settings (:data:`VARIANTS`: equality solref below the
``2 dt`` refsafe floor or in the direct ``(-stiffness, -damping)`` format, solver tolerance,
noslip, integrators, substeps, limit settings, a projection of the loops' positions and
velocities after each step, in a Python loop or compiled like the plant's fast path, after
every step or only when the misfit exceeds a gate) and each design (the presets and
``--random`` accepted designs of Table 2's box), the same drops and PWM draws as
:func:`falcon_twin.experiments.working_mode.check_design` (same seed: the same poses and draws
for every variant) give the largest loop misfit, the platform's distance
from ``kinematics.forward`` of the simulated motor angles, the angle past a stop and the mode
kept. Then the physics cost per simulated millisecond of every variant relative to the model's
defaults, timed in the same run (CPU time, one thread, best of ``--repeats``, variants
interleaved; ``mujoco.rollout``, or the variant's own loop for the projections, and a plain
Python ``mj_step`` loop of the defaults), beside the load average.

Nothing here changes the model's defaults: variants edit the compiled ``MjModel`` (or build at
another timestep). Writes the table to stdout and, with ``--json``, every figure. Variants
stiffer than the discrete stability limit (``eq_tc1_*``, ``eq_direct_k1_b2``,
``eq_direct_k2_b2``, ``sub2_eq_tc1``) blow up: MuJoCo prints a warning per reset rollout and
their rows show it (misfit of metres, modes left). All variants on 6 designs take about 5
minutes on this 2-core machine.

    .venv/bin/python experiments/loop_settings.py [--random 3] [--drops 30] [--pwm-runs 2]
        [--variants base,rk4,...]
"""

from __future__ import annotations

import argparse
import copy
import functools
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numba
import numpy as np
from mujoco import rollout

from falcon_twin import kinematics, workspace
from falcon_twin.experiments.results import write_json
from falcon_twin.experiments.working_mode import (
    _det_of_qpos,
    _initial_states,
    _sensor_model,
    _usable_poses,
    random_designs,
)
from falcon_twin.model import ModelIndex, limited_hinges, names
from falcon_twin.model.stops import working_stops
from falcon_twin.params import PRESETS, FalconParams
from falcon_twin.plant import fast

#: physics time the drops, the PWM draws and the checks are expressed in (the model's default)
CONTROL_DT = 0.001


@dataclass(frozen=True)
class Variant:
    """Settings of one candidate: the physics step is ``CONTROL_DT / nsub`` (``build`` scales
    every solref ``2 x timestep`` with it); ``edit`` changes the compiled model in place;
    ``project`` (Python loop) or ``c_project`` (compiled loop): a projection of the loops'
    positions and velocities after the steps whose misfit exceeds ``gate``."""

    label: str
    nsub: int = 1
    integrator: str = "implicitfast"
    edit: Callable[[mujoco.MjModel], None] | None = None
    project: bool = False
    c_project: bool = False  # :func:`_c_rollout`; with gate inf: that loop, never projecting
    gate: float = 0.0  # m; 0: project after every step
    mass_weighted: bool = False  # c_project in the kinetic-energy metric


def _eq_solref(ref):
    def edit(m):
        m.eq_solref[:] = ref
    return edit


def _no_refsafe_eq(tc_steps, zeta):
    def edit(m):
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_REFSAFE
        m.eq_solref[:] = (tc_steps * m.opt.timestep, zeta)
    return edit


def _direct_eq(k_dt2, b_dt):
    """Direct solref ``(-k, -b)`` with ``k = k_dt2 / dt^2`` and ``b = b_dt / dt`` (MuJoCo's
    modeling guide: b = damping / d_width, k = stiffness d(r) / d_width^2; no refsafe floor)."""
    def edit(m):
        dt = m.opt.timestep
        m.eq_solref[:] = (-k_dt2 / dt**2, -b_dt / dt)
    return edit


def _solver(tol=None, iterations=None, ls_iterations=None):
    def edit(m):
        if tol is not None:
            m.opt.tolerance = tol
        if iterations is not None:
            m.opt.iterations = iterations
        if ls_iterations is not None:
            m.opt.ls_iterations = ls_iterations
    return edit


def _noslip(n):
    def edit(m):
        m.opt.noslip_iterations = n
    return edit


def _limits(tc_steps=None, zeta=None, margin_deg=None, solimp=None):
    """Joint limits (and the base plate's pairs) with another solref/solimp or a margin."""
    def edit(m):
        dt = m.opt.timestep
        if tc_steps is not None:
            m.jnt_solref[:] = (tc_steps * dt, zeta)
            m.pair_solref[:] = (tc_steps * dt, zeta)
        if solimp is not None:
            m.jnt_solimp[:] = solimp
        if margin_deg is not None:
            hinge = m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE
            m.jnt_margin[hinge] = np.radians(margin_deg)
    return edit


VARIANTS = {
    "base": Variant("model defaults (eq solref 2dt/0.5, limits 2dt/1, implicitfast, 1 ms)"),
    "eq_tc2_z1": Variant("eq solref (2 dt, 1) (NOTES' first setting)",
                         edit=_eq_solref((0.002, 1.0))),
    "eq_tc1_z05": Variant("refsafe off, eq solref (1 dt, 0.5)", edit=_no_refsafe_eq(1.0, 0.5)),
    "eq_tc1_z1": Variant("refsafe off, eq solref (1 dt, 1)", edit=_no_refsafe_eq(1.0, 1.0)),
    "eq_tc15_z07": Variant("refsafe off, eq solref (1.5 dt, 0.7)", edit=_no_refsafe_eq(1.5, 0.7)),
    "eq_direct_k2_b1": Variant("eq direct solref k = 2/dt^2, b = 1/dt", edit=_direct_eq(2.0, 1.0)),
    "eq_direct_k1_b2": Variant("eq direct solref k = 1/dt^2, b = 2/dt", edit=_direct_eq(1.0, 2.0)),
    "eq_direct_k2_b2": Variant("eq direct solref k = 2/dt^2, b = 2/dt", edit=_direct_eq(2.0, 2.0)),
    "eq_direct_k05_b1": Variant("eq direct solref k = 0.5/dt^2, b = 1/dt",
                                edit=_direct_eq(0.5, 1.0)),
    "tol1e-12": Variant("Newton tolerance 1e-12, 200 iterations, 100 linesearch",
                        edit=_solver(1e-12, 200, 100)),
    "noslip10": Variant("noslip_iterations 10", edit=_noslip(10)),
    "implicit": Variant("integrator implicit", integrator="implicit"),
    "rk4": Variant("integrator rk4", integrator="rk4"),
    "sub2": Variant("2 substeps of 0.5 ms (solrefs 2 x 0.5 ms)", nsub=2),
    "sub3": Variant("3 substeps of 1/3 ms", nsub=3),
    "sub4": Variant("4 substeps of 0.25 ms", nsub=4),
    "lim_tc5": Variant("limits solref (5 dt, 1)", edit=_limits(5.0, 1.0)),
    "lim_tc10": Variant("limits solref (10 dt, 1)", edit=_limits(10.0, 1.0)),
    "lim_margin1": Variant("limits margin 1 deg", edit=_limits(margin_deg=1.0)),
    "lim_tc5_margin1": Variant("limits solref (5 dt, 1) + margin 1 deg",
                               edit=_limits(5.0, 1.0, margin_deg=1.0)),
    "sub2_eq_tc1": Variant("2 substeps + refsafe off, eq (1 dt, 0.5)", nsub=2,
                           edit=_no_refsafe_eq(1.0, 0.5)),
    "sub2_lim_tc5": Variant("2 substeps + limits solref (5 dt, 1)", nsub=2,
                            edit=_limits(5.0, 1.0)),
    "project": Variant("after every step: Newton projection of the loops' positions and "
                       "velocities (Python loop, mj_fwdPosition + numba solve)", project=True),
    "project_gated": Variant("the projection only after steps whose misfit exceeds 3e-6 m "
                             "(mj_kinematics check)", project=True, gate=3e-6),
    "project_gated8": Variant("the projection only after steps whose misfit exceeds 8e-6 m",
                              project=True, gate=8e-6),
    "c_loop": Variant("the compiled loop of the c_project variants without projecting "
                      "(mj_step2 + mj_step1 per step, numba + ctypes, as the plant's fast path)",
                      c_project=True, gate=np.inf),
    "c_project": Variant("compiled projection after every step", c_project=True, gate=0.0),
    "c_project_gated": Variant("compiled projection after steps whose misfit exceeds 3e-6 m",
                               c_project=True, gate=3e-6),
    "c_project_gated8": Variant("compiled projection after steps whose misfit exceeds 8e-6 m",
                                c_project=True, gate=8e-6),
    "c_project_gated8_M": Variant("compiled projection after steps whose misfit exceeds 8e-6 m, "
                                  "mass-weighted (M^-1)", c_project=True, gate=8e-6,
                                  mass_weighted=True),
    "c_project_gated3_M": Variant("compiled projection after steps whose misfit exceeds 3e-6 m, "
                                  "mass-weighted (M^-1)", c_project=True, gate=3e-6,
                                  mass_weighted=True),
    "c_project_gated8_M_margin05": Variant("c_project_gated8_M + limits margin 0.5 deg",
                                           c_project=True, gate=8e-6, mass_weighted=True,
                                           edit=_limits(margin_deg=0.5)),
    "sub2_lim_tc5_margin1": Variant("2 substeps + limits solref (5 dt, 1) + margin 1 deg",
                                    nsub=2, edit=_limits(5.0, 1.0, margin_deg=1.0)),
    "sub2_lim_tc10_margin1": Variant("2 substeps + limits solref (10 dt, 1) + margin 1 deg",
                                     nsub=2, edit=_limits(10.0, 1.0, margin_deg=1.0)),
    "lim_solimp_ramp": Variant("limits solimp (0.5, 0.9999, 1 deg wide): soft at first touch",
                               edit=_limits(solimp=(0.5, 0.9999, np.radians(1.0), 0.5, 2.0))),
    "lim_tc10_margin2": Variant("limits solref (10 dt, 1) + margin 2 deg",
                                edit=_limits(10.0, 1.0, margin_deg=2.0)),
    "implicit_sub2": Variant("integrator implicit, 2 substeps", integrator="implicit", nsub=2),
}

@functools.lru_cache(maxsize=32)
def _compiled(params: FalconParams, nsub: int, integrator: str) -> mujoco.MjModel:
    return _sensor_model(params, timestep=CONTROL_DT / nsub, integrator=integrator)


def variant_model(params: FalconParams, v: Variant) -> mujoco.MjModel:
    """The design's model with ``v``'s settings and framepos sensors on both balls of every
    loop (rod end, platform ball), as ``check_design``'s."""
    model = copy.copy(_compiled(params, v.nsub, v.integrator))
    if v.edit is not None:
        v.edit(model)
    return model


@numba.njit(cache=True)
def _min_norm(J, r, v, X=None):
    """Minimum-norm corrections ``dq``, ``dv`` of the loop residual ``r`` and of ``J v``, with
    ``X = J`` (Euclidean in joint space) or ``X = J M^-1`` (kinetic-energy metric): the
    plant's :func:`falcon_twin.plant.fast._loop_correction` (the regularised Gram matrix of
    18 rows of rank 15, one Cholesky factorisation for both right-hand sides)."""
    if X is None:
        X = J
    rhs = np.empty((J.shape[0], 2))
    rhs[:, 0] = r
    rhs[:, 1] = J @ v
    dq = np.empty(J.shape[1])
    dv = np.empty(J.shape[1])
    fast._loop_correction(X, J, rhs, dq, dv)
    return dq, dv


@numba.njit(cache=True)
def _misfit2(xpos, s1, s2):
    worst = 0.0
    for k in range(len(s1)):
        e = 0.0
        for j in range(3):
            e += (xpos[s1[k], j] - xpos[s2[k], j]) ** 2
        worst = max(worst, e)
    return worst


def _project(model, data, neq_rows):
    """One Gauss-Newton step on the loop residuals (efc_pos of the equality rows), then the
    velocities projected onto the loops' tangent space (minimum norm, :func:`_min_norm`)."""
    mujoco.mj_fwdPosition(model, data)
    J = data.efc_J[:neq_rows * model.nv].reshape(neq_rows, model.nv)
    dq, dv = _min_norm(J, data.efc_pos[:neq_rows], data.qvel)
    mujoco.mj_integratePos(model, data.qpos, dq, 1.0)
    data.qvel += dv


# The projection at C speed: the plant's fast path (falcon_twin.plant.fast) calls MuJoCo's C
# functions through ctypes from numba; the same bindings here for mj_step2/mj_step1,
# mj_jacSite, mj_integratePos and mj_solveM, on the live MjData (site_xpos, qpos, qvel are
# views of its buffer).
_c_step1, _c_step2 = fast._mj_step1, fast._mj_step2
_c_jac_site, _c_integrate_pos, _c_solve_m = fast._mj_jacSite, fast._mj_integratePos, \
    fast._mj_solveM


@numba.njit(cache=False)  # ctypes pointers: not cacheable on disk
def _c_rollout(model_ptr, data_ptr, ctrl_seq, ctrl, qpos, qvel, site_xpos, s1, s2, gate,
               nv, weighted, out_qpos, out_misfit):
    """``len(ctrl_seq)`` steps as ``mj_step2`` then ``mj_step1`` (positions current after
    each, as the plant's split stepping); after a step whose largest loop misfit exceeds
    ``gate`` (m; 0: every step; inf: never), one Gauss-Newton projection of the positions and
    a projection of the velocities (:func:`_min_norm` on the site Jacobians), then
    ``mj_step1`` again. Records qpos and the misfit after every step; returns the number of
    steps projected. ``weighted``: in the kinetic-energy metric (``M^-1`` from the
    factorisation ``mj_step1`` left, ``mj_solveM``)."""
    nl = len(s1)
    J = np.empty((3 * nl, nv))
    X = np.empty((3 * nl, nv))
    j1 = np.empty((3, nv))
    j2 = np.empty((3, nv))
    r = np.empty(3 * nl)
    gate2 = gate * gate
    projected = 0
    for t in range(ctrl_seq.shape[0]):
        for i in range(ctrl.shape[0]):
            ctrl[i] = ctrl_seq[t, i]
        _c_step2(model_ptr, data_ptr)
        _c_step1(model_ptr, data_ptr)
        worst = _misfit2(site_xpos, s1, s2)
        if worst > gate2:
            for k in range(nl):
                _c_jac_site(model_ptr, data_ptr, j1.ctypes.data, 0, s1[k])
                _c_jac_site(model_ptr, data_ptr, j2.ctypes.data, 0, s2[k])
                for a in range(3):
                    r[3 * k + a] = site_xpos[s1[k], a] - site_xpos[s2[k], a]
                    for b in range(nv):
                        J[3 * k + a, b] = j1[a, b] - j2[a, b]
            if weighted:
                _c_solve_m(model_ptr, data_ptr, X.ctypes.data, J.ctypes.data, 3 * nl)
                dq, dv = _min_norm(J, r, qvel, X)
            else:
                dq, dv = _min_norm(J, r, qvel)
            _c_integrate_pos(model_ptr, qpos.ctypes.data, dq.ctypes.data, 1.0)
            for b in range(nv):
                qvel[b] += dv[b]
            _c_step1(model_ptr, data_ptr)
            worst = _misfit2(site_xpos, s1, s2)
            projected += 1
        out_misfit[t] = math.sqrt(worst)
        for b in range(qpos.shape[0]):
            out_qpos[t, b] = qpos[b]
    return projected


def _c_projected_rollout(model, x0, ctrl, gate, weighted=False):
    """:func:`_c_rollout` for each initial state: (qpos (n, t, nq), misfit (n, t), fraction of
    steps projected)."""
    data = mujoco.MjData(model)
    sites = ModelIndex.of(model).loop_sites
    s1, s2 = sites[:, 0].astype(np.int64), sites[:, 1].astype(np.int64)
    n, nstep = ctrl.shape[:2]
    qpos = np.empty((n, nstep, model.nq))
    misfit = np.empty((n, nstep))
    projected = 0
    for k in range(n):
        mujoco.mj_setState(model, data, x0[k], mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(model, data)
        projected += _c_rollout(model._address, data._address, np.ascontiguousarray(ctrl[k]),
                                data.ctrl, data.qpos, data.qvel, data.site_xpos, s1, s2,
                                float(gate), model.nv, bool(weighted), qpos[k], misfit[k])
    return qpos, misfit, projected / (n * nstep)


def _projected_rollout(model, x0, ctrl, gate=0.0):
    """Like ``rollout.rollout`` (state and sensordata per step) for one thread, projecting
    after every ``mj_step`` (``gate > 0``: only when the loops' largest misfit after the step,
    from ``mj_kinematics``, exceeds it)."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(model, spec)
    data = mujoco.MjData(model)
    neq_rows = 3 * model.neq  # connects only, first in efc order
    sites = ModelIndex.of(model).loop_sites
    s1, s2 = sites[:, 0], sites[:, 1]
    gate2 = gate * gate
    n, nstep = ctrl.shape[:2]
    state = np.empty((n, nstep, nstate))
    sens = np.empty((n, nstep, model.nsensordata))
    projected = 0
    for k in range(n):
        mujoco.mj_setState(model, data, x0[k], spec)
        for t in range(nstep):
            data.ctrl[:] = ctrl[k, t]
            mujoco.mj_step(model, data)
            if gate2 > 0.0:
                mujoco.mj_kinematics(model, data)
                if _misfit2(data.site_xpos, s1, s2) > gate2:
                    _project(model, data, neq_rows)
                    projected += 1
            else:
                _project(model, data, neq_rows)
                projected += 1
            mujoco.mj_getState(model, data, state[k, t], spec)
            sens[k, t] = data.sensordata  # of the state before this step, as rollout's
    _projected_rollout.fraction = projected / (n * nstep)
    return state, sens


def evaluate(params: FalconParams, v: Variant, *, n_drops: int, drop_s: float, n_pwm: int,
             pwm_s: float, amp: float = 0.15, period: float = 0.05, fk_every_ms: int = 20,
             seed: int = 1, nthread: int = 1) -> dict:
    """Drops and random PWM of ``params`` with ``v``'s settings; the poses and PWM draws
    depend only on ``seed`` (the same for every variant)."""
    model = variant_model(params, v)
    p = working_stops(params).params
    idx = ModelIndex.of(model)
    rng = np.random.default_rng(seed)
    home = workspace.home_position(params)
    sign = np.sign(kinematics.det_Ar(params, home))
    hinges = limited_hinges(model)
    hadr = model.jnt_qposadr[hinges]
    lo, hi = model.jnt_range[hinges, 0], model.jnt_range[hinges, 1]
    knees = [model.joint(names.knee_joint(i)).qposadr[0] for i in names.LEGS]
    kadr = [list(hadr).index(a) for a in knees]
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    fk_every = fk_every_ms * v.nsub

    def run(x0, ctrl_ms):
        ctrl = np.repeat(ctrl_ms, v.nsub, axis=1)
        fraction = np.nan
        if v.c_project:
            qpos, mis, fraction = _c_projected_rollout(model, x0, ctrl, v.gate, v.mass_weighted)
            misfit = mis.max(axis=1)
        elif v.project:
            state, sens = _projected_rollout(model, x0, ctrl, v.gate)
            fraction = _projected_rollout.fraction
        else:
            state, sens = rollout.rollout([model] * len(x0), datas, x0, ctrl,
                                          nstep=ctrl.shape[1])
        if not v.c_project:
            qpos = state[..., 1:1 + model.nq]
            s = sens.reshape(*sens.shape[:2], -1, 2, 3)
            misfit = np.linalg.norm(s[..., 0, :] - s[..., 1, :], axis=-1).max(axis=(1, 2))
        # motor angles every CONTROL_DT of the first rollout (drop from home / PWM run 0)
        theta1 = qpos[0, v.nsub - 1::v.nsub][:, idx.motor_qpos]
        det = _det_of_qpos(p, model, qpos)
        left = int(np.count_nonzero(np.any(~(np.sign(det) == sign), axis=1)))
        sub = qpos[:, fk_every - 1::fk_every]
        th1 = sub[..., idx.motor_qpos].reshape(-1, 3)
        xyz = sub[..., idx.platform_qpos:idx.platform_qpos + 3].reshape(-1, 3)
        fk = kinematics.forward(params, th1)
        err = np.where(fk.converged, np.linalg.norm(fk.xyz - xyz, axis=-1), np.inf)
        past = np.maximum(lo - qpos[..., hadr], qpos[..., hadr] - hi)  # (n, t, joints)
        return dict(left=left, fk=float(err.max()), misfit=float(misfit.max()),
                    over=np.degrees(past.max(axis=(1, 2))),
                    knee_over=float(np.degrees(past[..., kadr].max())), theta1=theta1,
                    fraction=fraction)

    poses = np.concatenate([home[None], _usable_poses(p, n_drops - 1, rng)])
    x0 = _initial_states(model, p, poses)
    nd = int(round(drop_s / CONTROL_DT))
    d = run(x0, np.zeros((len(x0), nd, model.nu)))
    npw = int(round(pwm_s / CONTROL_DT))
    per = int(round(period / CONTROL_DT))
    draws = rng.uniform(-amp, amp, (n_pwm, -(-npw // per), model.nu))
    ctrl = np.repeat(draws, per, axis=1)[:, :npw]
    x_home = _initial_states(model, p, np.tile(home, (n_pwm, 1)))
    w = run(x_home, ctrl)
    return dict(design=params.name, variant=v.label, left_mode=d["left"] + w["left"],
                misfit_drop=d["misfit"], misfit_pwm=w["misfit"], fk_drop=d["fk"],
                fk_pwm=w["fk"], over_deg=float(d["over"].max()),
                over_home_deg=float(d["over"][0]), knee_over_deg=d["knee_over"],
                projected=float(np.nanmean([d["fraction"], w["fraction"]]))
                if v.project or v.c_project else 0.0,
                theta1_home_drop=d["theta1"], theta1_pwm=w["theta1"])


def physics_cost(params: FalconParams, variants: dict, *, seconds: float = 2.0,
                 repeats: int = 3, seed: int = 4) -> dict:
    """CPU seconds per simulated millisecond of each variant, relative to ``"base"``: one
    thread, a PWM run from home (+-15 % redrawn every 50 ms, so stops are hit), best of
    ``repeats`` rounds with the variants interleaved. Projected variants are timed as their
    Python loop and also against a plain Python ``mj_step`` loop of the defaults."""
    rng = np.random.default_rng(seed)
    n_ms = int(round(seconds / CONTROL_DT))
    draws = rng.uniform(-0.15, 0.15, (-(-n_ms // 50), 3))
    ctrl_ms = np.repeat(draws, 50, axis=0)[None, :n_ms]
    p = working_stops(params).params
    home = workspace.home_position(params)
    setups = {}
    for key, v in variants.items():
        model = variant_model(params, v)
        x0 = _initial_states(model, p, home[None])
        setups[key] = (model, x0, np.repeat(ctrl_ms, v.nsub, axis=1), v)
    base_model = setups["base"][0]
    best = {k: np.inf for k in setups} | {"python_loop_base": np.inf}
    data = {k: mujoco.MjData(s[0]) for k, s in setups.items()}
    with rollout.Rollout(nthread=1) as runner:
        for _ in range(repeats):
            for key, (model, x0, ctrl, v) in setups.items():
                t = time.process_time()
                if v.c_project:
                    _c_projected_rollout(model, x0, ctrl, v.gate, v.mass_weighted)
                elif v.project:
                    _projected_rollout(model, x0, ctrl, v.gate)
                else:
                    runner.rollout([model], [data[key]], x0, ctrl, nstep=ctrl.shape[1])
                best[key] = min(best[key], time.process_time() - t)
            # the defaults in a plain Python mj_step loop (how SimBackend steps)
            model, x0, ctrl, _ = setups["base"]
            d = mujoco.MjData(base_model)
            mujoco.mj_setState(model, d, x0[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
            t = time.process_time()
            for u in ctrl[0]:
                d.ctrl[:] = u
                mujoco.mj_step(model, d)
            best["python_loop_base"] = min(best["python_loop_base"], time.process_time() - t)
    per_ms = {k: b / n_ms for k, b in best.items()}
    return {k: {"cpu_us_per_ms": 1e6 * t, "ratio": t / per_ms["base"]}
            for k, t in per_ms.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=3, help="random designs besides the presets")
    ap.add_argument("--design-seed", type=int, default=15)
    ap.add_argument("--seed", type=int, default=1, help="drops and PWM draws")
    ap.add_argument("--drops", type=int, default=30)
    ap.add_argument("--drop-s", type=float, default=0.6)
    ap.add_argument("--pwm-runs", type=int, default=2)
    ap.add_argument("--pwm-s", type=float, default=5.0)
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated, of: {', '.join(VARIANTS)}")
    ap.add_argument("--cost-robot", default="optimized", choices=sorted(PRESETS))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-cost", action="store_true")
    ap.add_argument("--no-eval", action="store_true", help="only the physics cost")
    ap.add_argument("--json", default=None, metavar="FILE")
    args = ap.parse_args(argv)
    keys = [k.strip() for k in args.variants.split(",") if k.strip()]
    unknown = [k for k in keys if k not in VARIANTS]
    if unknown:
        print(f"FAILED: unknown variants {unknown}; valid: {', '.join(VARIANTS)}")
        return 2
    if "base" not in keys:
        keys.insert(0, "base")
    designs = [FalconParams.preset(p) for p in sorted(PRESETS)]
    designs += random_designs(args.random, seed=args.design_seed)[0]
    print(f"{len(designs)} designs, {args.drops} drops of {args.drop_s} s, {args.pwm_runs} PWM "
          f"runs of {args.pwm_s} s (+-15 %, 50 ms), seed {args.seed}; load "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    rows, summary = [], {}
    hdr = (f"{'variant':22s} {'misfit drop':>11s} {'misfit pwm':>10s} {'fk drop':>8s} "
           f"{'fk pwm':>8s} {'past':>5s} {'home':>5s} {'knee':>5s} {'left':>4s} "
           f"{'dth drop':>8s} {'dth pwm':>8s} {'proj':>5s}  worst design")
    print(hdr)
    t0 = time.perf_counter()
    reference = {}
    for key in ([] if args.no_eval else keys):
        v = VARIANTS[key]
        res = [evaluate(p, v, n_drops=args.drops, drop_s=args.drop_s, n_pwm=args.pwm_runs,
                        pwm_s=args.pwm_s, seed=args.seed) for p in designs]
        # how far the motor angles move from the defaults' (deg): the drop from home, and
        # the first 0.5 s of PWM run 0 (later the runs diverge: stop impacts are chaotic)
        for r in res:
            th_d, th_p = r.pop("theta1_home_drop"), r.pop("theta1_pwm")[:500]
            ref_d, ref_p = reference.setdefault(r["design"], (th_d, th_p))
            r["dtheta_drop_deg"] = float(np.degrees(np.abs(th_d - ref_d).max()))
            r["dtheta_pwm_deg"] = float(np.degrees(np.abs(th_p - ref_p).max()))
            rows.append({"key": key, **r})
        worst = max(res, key=lambda r: max(r["misfit_drop"], r["misfit_pwm"]))
        s = {f: max(r[f] for r in res) for f in ("misfit_drop", "misfit_pwm", "fk_drop",
                                                  "fk_pwm", "over_deg", "over_home_deg",
                                                  "knee_over_deg", "dtheta_drop_deg",
                                                  "dtheta_pwm_deg", "projected")}
        s["left_mode"] = sum(r["left_mode"] for r in res)
        s["meets"] = bool(max(s["misfit_drop"], s["misfit_pwm"]) < 1e-5
                          and max(s["fk_drop"], s["fk_pwm"]) < 1e-4 and s["left_mode"] == 0)
        summary[key] = s
        print(f"{key:22s} {s['misfit_drop']:11.2e} {s['misfit_pwm']:10.2e} {s['fk_drop']:8.1e} "
              f"{s['fk_pwm']:8.1e} {s['over_deg']:5.2f} {s['over_home_deg']:5.2f} "
              f"{s['knee_over_deg']:5.2f} {s['left_mode']:4d} {s['dtheta_drop_deg']:8.3f} "
              f"{s['dtheta_pwm_deg']:8.3f} {s['projected']:5.3f}  {worst['design']}"
              f"{'  meets' if s['meets'] else ''}", flush=True)
    print(f"(max over designs; misfit, fk in m; past/home/knee: deg past a stop in any drop / the "
          f"drop from home / a knee; dth: largest motor-angle change from the defaults' run, deg, "
          f"in the drop from home / the first 0.5 s of PWM; proj: fraction of steps projected; "
          f"{time.perf_counter() - t0:.0f} s)")
    cost = {}
    if not args.no_cost:
        load0 = os.getloadavg()[0]
        cost = physics_cost(FalconParams.preset(args.cost_robot),
                            {k: VARIANTS[k] for k in keys}, repeats=args.repeats)
        print(f"physics cost ({args.cost_robot}, 2 s of random PWM, CPU time, 1 thread, best of "
              f"{args.repeats}; load {load0:.2f} -> {os.getloadavg()[0]:.2f}):")
        for k, c in cost.items():
            print(f"  {k:22s} {c['cpu_us_per_ms']:8.1f} us per simulated ms  x{c['ratio']:.2f}")
    if args.json:
        write_json(args.json, {"args": vars(args), "rows": rows, "summary": summary,
                               "cost": cost,
                               "variants": {k: VARIANTS[k].label for k in keys}})
    return 0


if __name__ == "__main__":
    sys.exit(main())

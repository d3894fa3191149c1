"""Does a generated model stay in its working assembly mode? Drops and random PWM, batched.

For one design: ``n_drops`` unpowered drops under gravity from random usable poses (within the
model's stops, :func:`falcon_twin.model.working_stops`), each ``drop_s`` long, and ``n_pwm``
runs of open-loop random PWM from home (uniform +-``amp`` duty on each motor, redrawn every
``period`` s) ``pwm_s`` long, all stepped as every simulator user steps the robot: the
plant's compiled period (:class:`falcon_twin.plant.batch.BatchPlant`, one control period of
one physics step), with its projection of the loops after a step that left them open by more
than ``loop_gate`` (``loop_stop_gate`` at a stop: :func:`falcon_twin.plant.fast.close_loops`;
a plain ``mujoco.rollout`` cannot project). Checked:

- the assembly mode at every step: the sign of ``det A_r`` (eqs 22-26) of the simulated joint
  angles (motor theta1, knee, rod a's theta3) equals the home's;
- the platform against :func:`falcon_twin.kinematics.forward` of the simulated motor angles
  from its default guess, every ``fk_every`` steps;
- the largest loop misfit (both balls of every loop) of the state after every step;
- how far any joint passes its stop (deg) during the drops (the first starts at home);
- the lowest platform z (the base plate's top is at ``PLATE_TOP``).

:func:`run_experiment` runs that check on the presets and random designs of Table 2's box
(``experiments/working_mode.py``) against the goals of issue 15, part 3 (:data:`GOALS`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import mujoco
import numpy as np
from tqdm import tqdm

from falcon_twin import kinematics, workspace
from falcon_twin.model import (
    AssemblyError,
    ModelIndex,
    build,
    limited_hinges,
    names,
    qpos_from_angles,
)
from falcon_twin.model.mjcf import plate_radius
from falcon_twin.model.stops import working_stops
from falcon_twin.params import PRESETS, FalconParams
from falcon_twin.plant import fast
from falcon_twin.plant.batch import BatchPlant

__all__ = ["TABLE2_BOX", "GOALS", "ModeReport", "random_designs", "check_design",
           "run_experiment", "format_goals"]

#: Table 2's box of the thesis (m); c, s, phi and the joint ranges are the original's
TABLE2_BOX = {"a": (0.06, 0.15), "b": (0.06, 0.30), "d": (0.01, 0.04), "r": (0.02, 0.15),
              "pv0": (0.01, 0.10)}


@dataclass(frozen=True)
class ModeReport:
    """Figures of :func:`check_design` (SI; ``overshoot_deg`` in degrees)."""

    design: str
    n_drops: int
    n_pwm: int
    left_mode: int  # rollouts in which sign(det A_r) ever differed from the home's
    fk_err_drop: float  # m, largest |platform - forward(theta1)| during the drops
    fk_err_pwm: float  # m, the same under random PWM
    misfit_drop: float  # m, largest loop misfit during the drops
    misfit_pwm: float  # m, the same under random PWM
    overshoot_deg: float  # largest angle past a stop during the drops
    overshoot_home_deg: float  # the same in the drop from home (the first drop)
    z_min: float  # m, lowest platform z of all runs

    def as_dict(self) -> dict:
        return asdict(self)


def random_designs(n: int, seed: int = 0, base: FalconParams | None = None):
    """``n`` random designs in :data:`TABLE2_BOX` that :func:`falcon_twin.model.build` accepts,
    and the refusals met on the way: ``(designs, [(params, reason), ...])``."""
    base = FalconParams.preset("original") if base is None else base
    rng = np.random.default_rng(seed)
    designs, refused = [], []
    while len(designs) < n:
        values = {k: float(rng.uniform(*v)) for k, v in TABLE2_BOX.items()}
        params = base.replace(name=f"random{seed}-{len(designs) + len(refused)}", **values)
        try:
            build(params)
        except AssemblyError as exc:
            refused.append((params, str(exc)))
            continue
        designs.append(params)
    return designs, refused


def _sensor_model(params: FalconParams, **build_options) -> mujoco.MjModel:
    """The design's model (``build_options`` to :func:`falcon_twin.model.build`) with framepos
    sensors on both balls of every rod, whose distances are the loops' misfit."""
    spec = build(params, **build_options)
    for i in names.LEGS:
        for w in names.RODS:
            for site in (names.rod_end_site(i, w), names.platform_site(i, w)):
                spec.add_sensor(type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
                                objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site)
    return spec.compile()


def _det_of_qpos(params: FalconParams, model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """``det A_r`` (eqs 22-26) ``(...)`` of the joint angles in ``qpos (..., nq)``."""
    def q(name):
        return qpos[..., model.joint(name).qposadr[0]]

    th1 = np.stack([q(names.motor_joint(i)) for i in names.LEGS], axis=-1)
    th2 = th1 + np.stack([q(names.knee_joint(i)) for i in names.LEGS], axis=-1)
    th3 = np.stack([q(names.rod_joint(i, names.RODS[0])) for i in names.LEGS], axis=-1)
    nan = np.full(th1.shape, np.nan)
    ik = kinematics.IKResult(th1, th2, th3, nan, nan, nan, nan)
    A, _ = kinematics.constraint_matrices(params, ik)
    return np.linalg.det(A)


def _initial_states(model, params, xyz) -> np.ndarray:
    ik = kinematics.inverse(params, xyz)
    qpos = qpos_from_angles(model, xyz, ik.theta1, ik.theta2, ik.theta3)
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    out = np.empty((len(xyz), mujoco.mj_stateSize(model, spec)))
    for k, q in enumerate(qpos):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        mujoco.mj_getState(model, data, out[k], spec)
    return out


def _usable_poses(params: FalconParams, n: int, rng) -> np.ndarray:
    reach = params.a + params.b + 2.0 * params.d + abs(params.r - params.c)
    found = np.empty((0, 3))
    while len(found) < n:
        pts = rng.uniform([-reach, -reach, 0.0], [reach, reach, 2.0 * reach], (20000, 3))
        found = np.concatenate([found, pts[workspace.usable(params, pts)]])
    return found[:n]


def check_design(
    params: FalconParams,
    *,
    n_drops: int = 200,
    drop_s: float = 1.0,
    n_pwm: int = 4,
    pwm_s: float = 5.0,
    amp: float = 0.15,
    period: float = 0.05,
    fk_every: int = 20,
    seed: int = 0,
    nthread: int = 1,
    loop_gate: float | None = fast.LOOP_GATE,
    loop_stop_gate: float = fast.LOOP_STOP_GATE,
) -> ModeReport:
    """Drops and random PWM of ``params``' model (module docstring); the first drop starts
    at home. ``nthread``: 1 (default) steps the robots on one thread, more on numba's threads
(a parallel call per physics step: slower than one thread on a shared 2-core machine);
    ``loop_gate`` (m, None: never project) and ``loop_stop_gate`` (m) as
    :class:`~falcon_twin.plant.core.Plant`'s."""
    stops = working_stops(params)
    p = stops.params
    model = build(params).compile()
    idx = ModelIndex.of(model)
    rng = np.random.default_rng(seed)
    dt = model.opt.timestep
    home = workspace.home_position(params)
    sign = np.sign(kinematics.det_Ar(params, home))
    hinges = limited_hinges(model)
    hadr = model.jnt_qposadr[hinges]
    lo, hi = model.jnt_range[hinges, 0], model.jnt_range[hinges, 1]

    def run(x0, ctrl, nstep):
        batch = BatchPlant(params, len(x0), parallel=nthread > 1 and len(x0) > 1,
                           loop_gate=loop_gate, loop_stop_gate=loop_stop_gate)
        m = batch.model
        for d, x in zip(batch.datas, x0, strict=True):
            mujoco.mj_setState(m, d, x, mujoco.mjtState.mjSTATE_FULLPHYSICS)
            mujoco.mj_forward(m, d)
        batch.time[:] = x0[:, 0]
        qpos = np.empty((len(x0), nstep, m.nq))
        misfit = bad = 0.0
        for t in range(nstep):
            out = batch.step(ctrl[:, t], 1)
            misfit = max(misfit, float(out[:, fast.OUT_MISFIT].max()))
            bad += float(out[:, fast.OUT_BAD].sum())
            for k, d in enumerate(batch.datas):
                qpos[k, t] = d.qpos
        if bad > 0:
            raise RuntimeError(f"{params.name}: the simulation diverged (MuJoCo reset a "
                               f"blown-up state {bad:.0f} times)")
        det = _det_of_qpos(p, model, qpos)
        left = np.any(~(np.sign(det) == sign), axis=1)
        sub = qpos[:, fk_every - 1::fk_every]
        th1 = sub[..., idx.motor_qpos].reshape(-1, 3)
        xyz = sub[..., idx.platform_qpos:idx.platform_qpos + 3].reshape(-1, 3)
        fk = kinematics.forward(params, th1)
        err = np.where(fk.converged, np.linalg.norm(fk.xyz - xyz, axis=-1), np.inf)
        over = np.degrees(np.max(np.maximum(lo - qpos[..., hadr], qpos[..., hadr] - hi),
                                 axis=(1, 2)))
        zmin = float(np.min(qpos[..., idx.platform_qpos + 2]))
        return left, float(np.max(err)), misfit, over, zmin

    poses = np.concatenate([home[None], _usable_poses(p, n_drops - 1, rng)])
    x0 = _initial_states(model, p, poses)
    nd = int(round(drop_s / dt))
    left_d, fk_d, mis_d, over_d, z_d = run(x0, np.zeros((len(x0), nd, model.nu)), nd)
    npw = int(round(pwm_s / dt))
    per = int(round(period / dt))
    draws = rng.uniform(-amp, amp, (n_pwm, -(-npw // per), model.nu))
    ctrl = np.repeat(draws, per, axis=1)[:, :npw]
    x_home = _initial_states(model, p, np.tile(home, (n_pwm, 1)))
    left_p, fk_p, mis_p, _, z_p = run(x_home, ctrl, npw)
    return ModeReport(
        design=params.name, n_drops=n_drops, n_pwm=n_pwm,
        left_mode=int(np.count_nonzero(left_d) + np.count_nonzero(left_p)),
        fk_err_drop=fk_d, fk_err_pwm=fk_p, misfit_drop=mis_d, misfit_pwm=mis_p,
        overshoot_deg=float(over_d.max()), overshoot_home_deg=float(over_d[0]),
        z_min=min(z_d, z_p),
    )


#: issue 15, part 3: what every design must do in the drops and the PWM runs. The stop goal
#: is the issue's: the unpowered robot falling from home onto its stops. Drops from random
#: poses hit the stops faster (a crank at 21.8 rad/s moves 1.25 deg in the one 1 ms step
#: before its limit row exists), so there the overshoot is reported, not a goal.
GOALS = ("never the other assembly mode", "platform within 1e-4 m of forward",
         "no stop passed by more than 1 deg falling from home", "loop misfit under 1e-5 m")


def run_experiment(n_random: int = 20, *, seed: int = 15, n_drops: int = 200,
                   drop_s: float = 0.6, n_pwm: int = 2, pwm_s: float = 5.0,
                   stream=None, progress: bool = False,
                   loop_gate: float | None = fast.LOOP_GATE,
                   designs: tuple[FalconParams, ...] = ()) -> dict:
    """:func:`check_design` on every preset, the given ``designs`` (parameter files a user
    or the designer saved) and ``n_random`` random designs of Table 2's box
    (:func:`random_designs` with ``seed``; those ``model.build`` refuses are listed), then
    :data:`GOALS` over them. Returns ``{"rows", "goals", "worst", "refused", "seconds"}``: one
    row per design (:class:`ModeReport` fields, the stops :func:`~falcon_twin.model.
    working_stops` moved, the base plate's radius, m), each goal met or not, the worst
    figures, the refused designs (name, reason) and the run's wall time (s). The table is
    printed to ``stream`` (None: silent) a row as each design is done; ``progress``: a tqdm
    bar of the designs on stderr; ``loop_gate``: :func:`check_design`'s (None: the plain MuJoCo
    stepping, without the loop projection)."""
    def say(line: str) -> None:
        if stream is not None:
            print(line, file=stream, flush=True)

    t0 = time.perf_counter()
    designs = [FalconParams.preset(p) for p in sorted(PRESETS)] + list(designs)
    extra, refused = random_designs(n_random, seed=seed)
    designs += extra
    say(f"{len(extra)} random designs accepted by model.build, {len(refused)} refused")
    for p, why in refused:
        say(f"  refused {p.name}: {why}")
    rows = []
    w = max([12, *(len(p.name) for p in designs)])
    say(f"{'design':{w}s} {'a b d r pv0 (mm)':22s} {'plate':>5s} {'left':>4s} {'fk drop':>8s} "
        f"{'fk pwm':>8s} {'mis drop':>8s} {'mis pwm':>8s} {'over':>5s} {'home':>5s} "
        f"{'z min':>6s}  stops moved")
    for p in tqdm(designs, desc="working-mode", unit="design", disable=not progress):
        r = check_design(p, n_drops=n_drops, drop_s=drop_s, n_pwm=n_pwm, pwm_s=pwm_s,
                         loop_gate=loop_gate)
        stops = working_stops(p)
        geo = " ".join(f"{getattr(p, k) * 1e3:.0f}" for k in ("a", "b", "d", "r", "pv0"))
        say(f"{p.name:{w}s} {geo:22s} {plate_radius(stops.params) * 1e3:5.0f} "
            f"{r.left_mode:4d} {r.fk_err_drop:8.1e} {r.fk_err_pwm:8.1e} {r.misfit_drop:8.1e} "
            f"{r.misfit_pwm:8.1e} {r.overshoot_deg:5.2f} {r.overshoot_home_deg:5.2f} "
            f"{r.z_min * 1e3:6.1f}  {'; '.join(stops.changes) or '-'}")
        rows.append({**r.as_dict(), "stops_moved": list(stops.changes),
                     "plate_radius": plate_radius(stops.params)})
    say("(fk: |platform - kinematics.forward(theta1)| m; mis: largest loop misfit m; over/home: "
        "deg past a stop in the drops / the drop from home; z min: lowest platform z mm; "
        "plate: base plate radius mm)")
    met = (all(r["left_mode"] == 0 for r in rows),
           all(max(r["fk_err_drop"], r["fk_err_pwm"]) < 1e-4 for r in rows),
           all(r["overshoot_home_deg"] <= 1.0 for r in rows),
           all(max(r["misfit_drop"], r["misfit_pwm"]) < 1e-5 for r in rows))
    worst = {k: float(np.max([r[k] for r in rows])) for k in
             ("fk_err_drop", "fk_err_pwm", "misfit_drop", "misfit_pwm", "overshoot_home_deg",
              "overshoot_deg")}
    return {"rows": rows, "goals": dict(zip(GOALS, met, strict=True)), "worst": worst,
            "refused": [(p.name, why) for p, why in refused],
            "seconds": time.perf_counter() - t0}


def format_goals(result: dict) -> str:
    """Each goal met or not, the worst figures and the time; FAILED with the goals missed."""
    lines = [f"  {goal}: {'met' if met else 'NOT met'}" for goal, met in result["goals"].items()]
    lines.append(f"  worst: {', '.join(f'{k} {v:.3g}' for k, v in result['worst'].items())}; "
                 f"{result['seconds']:.0f} s")
    missed = [g for g, m in result["goals"].items() if not m]
    if missed:
        lines.append(f"FAILED: {'; '.join(missed)}")
    return "\n".join(lines)

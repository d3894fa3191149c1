"""Parametrised MJCF of the Falcon with equality-constrained closed loops, built with MjSpec.

Topology of leg i (NOTES, MuJoCo model), every body defined in its home pose with a
world-aligned frame, so each hinge's ``ref`` is its home angle and ``qpos`` reads the thesis's
angles directly:

- ``crank{i}``: hinge ``theta1_{i}`` at the motor point ``O_i`` (eq 8: ``O_i = r u_i - pv0 v_i``),
  axis ``-v_i`` so that positive theta1 turns ``u_i`` toward ``+z`` (eqs 5, 7); link a.
- ``knee{i}``: hinge ``knee_{i}`` at the knee ``B_i = O_i + a e1``, axis ``-v_i``, qpos
  ``theta2 - theta1`` (the thesis's theta2 is absolute); carries the arm ``2d`` along ``e2``
  to ``C_i = B_i + 2d e2`` (eqs 5-7 depend on ``d + e`` only, NOTES).
- ``rod{i}a``, ``rod{i}b``: hinges ``theta3_{i}a/b`` at ``C_i +- d v_i`` with axis
  ``n = v_i x e2``, qpos theta3; rods of length b along ``sin(th3) e2 + cos(th3) v_i`` (eq 6).
- each rod end is closed onto the free-jointed ``platform`` at ``p + c u_i - s v_i +- d v_i``
  by a site-based ``connect``: the two balls of a leg lie on a line parallel to the motor
  axis, which leaves the platform three translations (18 equality rows of rank 15).

The ``platform`` body's origin is the platform point p of eqs 5-8. Motors act on theta1 with
the DC motor law of :mod:`falcon_twin.motor` (ctrl = PWM duty in [-1, 1]); rotor inertia and
damping enter as ``armature = I_m n^2``, ``damping = c_d n^2`` (ERRATA, dynamics).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import mujoco
import numpy as np

from falcon_twin import kinematics, motor, workspace
from falcon_twin.model import names
from falcon_twin.model.analysis import loop_misfit, mobility
from falcon_twin.model.home import AssemblyError, HomePose, home_pose
from falcon_twin.model.stops import PLATE_TOP, _sample, _widened, working_stops
from falcon_twin.params import FalconParams

__all__ = [
    "MASS_MODELS",
    "INTEGRATORS",
    "LegGeometry",
    "leg_geometry",
    "build",
    "compile_model",
    "EQ_SOLIMP",
    "EQ_DAMPRATIO",
    "LIMIT_SOLIMP",
    "LIMIT_DAMPRATIO",
    "PLATE_TOP",
    "plate_radius",
    "AUX_MASS",
    "CLOSURE_TOL",
]

MASS_MODELS = ("realistic", "lumped")
INTEGRATORS = {
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
}
#: equality impedance (NOTES: at least 0.99 0.999); solref is (2 x timestep, EQ_DAMPRATIO)
EQ_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: With timeconst 2 dt MuJoCo's reference acceleration ``-b v - k r`` has ``b dt = 1`` and
#: ``k dt^2 = 1 / (4 zeta^2)``; it has no ``J_dot qvel`` term, so a loop moving on a curve lags by
#: about ``(J_dot qvel) / k``. zeta = 0.5 gives ``k dt^2 = 1`` (the discrete error dynamics of
#: semi-implicit Euler then settle in one step, the stiffest stable choice) and 4x less drift
#: than zeta = 1 (NOTES' setting: 1.8e-5 -> 4.8e-6 m on the original at 15 rad/s).
EQ_DAMPRATIO = 0.5
#: joint stops and the base plate: solref (2 x timestep, LIMIT_DAMPRATIO), this impedance.
#: MuJoCo's defaults (0.02 s, 0.9-0.95) let the optimized robot's knee pass its stop by 4.5 deg
#: at impact; these 0.5-0.7 deg in drops from random poses (a joint moves up to v dt into its
#: stop before the limit row exists; a 5 ms timeconst cut the loop misfit at impact by a third
#: but passed the stops by up to 1.6 deg).
LIMIT_SOLIMP = (0.99, 0.9999, 0.001, 0.5, 2.0)
LIMIT_DAMPRATIO = 1.0
_PLATE_CLEARANCE = 0.002  # m, between the plate's rim and any rod at a usable point
#: mass (kg) of the bodies the lumped model (thesis 3.4) treats as massless (ERRATA: tiny, > 0)
AUX_MASS = 1e-7
_AUX_INERTIA = 1e-12  # kg m^2, with AUX_MASS
#: largest loop misfit (m) at home accepted by :func:`build`
CLOSURE_TOL = 1e-9
_ROD_RADIUS = 0.003  # m, realistic rods as solid cylinders (inertia and drawing)
_PROBE_RANGE = np.deg2rad(60.0)  # passive spherical joint, cone half-angle per axis
_PROBE_DAMPING = 1e-3  # N m s/rad, passive probe joint
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class LegGeometry:
    """World points (3,) m and unit axes (3,) of one leg at a pose (eqs 5-8)."""

    u: np.ndarray  # leg frame u axis (eq 8)
    v: np.ndarray  # leg frame v axis = motor axis direction (eq 8)
    O: np.ndarray  # motor hinge, joint A
    B: np.ndarray  # knee, joint B
    C: np.ndarray  # end of the knee arm 2d
    e1: np.ndarray  # direction of link a
    e2: np.ndarray  # direction of the knee arm (absolute theta2)
    n: np.ndarray  # rod hinge axis, v x e2
    rod_dir: np.ndarray  # direction of both rods
    rod_base: tuple[np.ndarray, np.ndarray]  # rod hinges, C + d v and C - d v
    rod_end: tuple[np.ndarray, np.ndarray]  # rod ends (ball centres)
    platform_offset: tuple[np.ndarray, np.ndarray]  # ball centres relative to p


def leg_geometry(params: FalconParams, pose: HomePose) -> list[LegGeometry]:
    """Joint positions and axes of the three legs at ``pose`` (eqs 5-8; ERRATA E4 for s)."""
    legs = []
    for i, phi in enumerate(params.phi):
        u = np.array([np.cos(phi), np.sin(phi), 0.0])  # row 1 of R(phi) (eq 8)
        v = np.array([-np.sin(phi), np.cos(phi), 0.0])  # row 2 of R(phi) (eq 8)
        th1, th2, th3 = pose.theta1[i], pose.theta2[i], pose.theta3[i]
        O = params.r * u - params.pv0 * v  # p_uvw = 0 (eq 8)
        e1 = np.cos(th1) * u + np.sin(th1) * _Z  # a cos th1, a sin th1 (eqs 5, 7)
        e2 = np.cos(th2) * u + np.sin(th2) * _Z  # cos th2, sin th2 (eqs 5, 7)
        B = O + params.a * e1
        C = B + 2.0 * params.d * e2  # 2d (eqs 5, 7)
        rod_dir = np.sin(th3) * e2 + np.cos(th3) * v  # b sin th3, b cos th3 (eqs 5-7)
        base = (C + params.d * v, C - params.d * v)
        end = (base[0] + params.b * rod_dir, base[1] + params.b * rod_dir)
        off = params.c * u - params.s * v  # E = p + c u - s v (eqs 5, 6)
        legs.append(
            LegGeometry(
                u, v, O, B, C, e1, e2, np.cross(v, e2), rod_dir, base, end,
                (off + params.d * v, off - params.d * v),
            )
        )
    return legs


def _rod_inertia(mass: float, length: float, axis: np.ndarray, radius: float) -> np.ndarray:
    """Full inertia (6,) [xx yy zz xy xz yz] of a solid cylinder about its centre."""
    perp = mass * (3.0 * radius**2 + length**2) / 12.0
    ax = mass * radius**2 / 2.0
    I = perp * np.eye(3) + (ax - perp) * np.outer(axis, axis)
    return np.array([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


def _set_inertial(body, mass: float, ipos, full: np.ndarray) -> None:
    body.explicitinertial = True
    body.mass = float(mass)
    body.ipos = np.asarray(ipos, dtype=float)
    body.fullinertia = full


def _set_aux(body) -> None:
    i = _AUX_INERTIA
    _set_inertial(body, AUX_MASS, np.zeros(3), np.array([i, i, i, 0.0, 0.0, 0.0]))


def _capsule(body, p0, p1, radius: float, rgba, name: str = "") -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=np.concatenate([p0, p1]),
        size=[radius, 0.0, 0.0],
        rgba=rgba,
        contype=0,
        conaffinity=0,
        group=1,
    )


_CRANK_RGBA = [0.20, 0.35, 0.75, 1.0]
_KNEE_RGBA = [0.35, 0.35, 0.35, 1.0]
_ROD_RGBA = [0.85, 0.55, 0.15, 1.0]
_PLATFORM_RGBA = [0.15, 0.65, 0.35, 1.0]


def build(
    params: FalconParams,
    mass_model: str = "realistic",
    probe: bool = False,
    *,
    home=None,
    timestep: float = 0.001,
    loops: bool = True,
    knee_mass: float | None = None,
    integrator: str = "implicitfast",
    gravity=(0.0, 0.0, -9.81),
) -> mujoco.MjSpec:
    """The MJCF of ``params`` as an :class:`mujoco.MjSpec`, assembled at keyframe ``home``.

    Parameters
    ----------
    params : the robot.
    mass_model : ``"realistic"`` (uniform crank ``m_a``, uniform rods ``m_b`` each, a knee piece
        of ``knee_mass``, platform ``m_c``, dry friction on the motors) or ``"lumped"`` (thesis
        3.4 exactly: uniform crank carrying ``m_b`` at the knee B, each rod a point mass
        ``m_b / 2`` at its end E (it moves with the platform, so platform plus rod ends is
        ``m_p = 3 m_b + m_c``, eq 37), platform ``m_c``; the knee body gets ``AUX_MASS``;
        no dry friction).
    probe : add the TRUS probe (thesis 5.1): a passive spherical joint without roll (two
        hinges) on the platform and a probe body, 2 more DOF.
    home : platform position (3,) m of the keyframe; default
        :func:`falcon_twin.workspace.home_position`.
    timestep : physics step (s); the loops' ``solref`` is ``2 * timestep`` (NOTES).
    loops : False leaves the loops open (same tree, no equality constraints; benchmarks).
    knee_mass : mass of each knee piece in the realistic model, kg (default ``m_b / 2``).
    integrator : one of :data:`INTEGRATORS`. ``"implicitfast"`` (NOTES) keeps the loops within
        about 6 um up to 8 rad/s at the joints; the drift grows with speed squared, and
        ``"rk4"`` cuts it about 50x at 3.6x the cost.
    gravity : gravity vector (3,) m/s^2 in the base frame; the thesis's mounting (3.4,
        assumption 1) is the default ``(0, 0, -9.81)``, as in :mod:`falcon_twin.dynamics`.

    Raises
    ------
    AssemblyError (a ValueError) naming the parameter and the reason when the home is
    unreachable, a leg cannot close, the home is singular, or the compiled model does not
    close its loops or leave 3 (5 with the probe) DOF at home.
    """
    if mass_model not in MASS_MODELS:
        raise ValueError(f"mass_model must be one of {MASS_MODELS}, got {mass_model!r}")
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {tuple(INTEGRATORS)}, got {integrator!r}")
    if not (isinstance(timestep, int | float) and 0 < timestep <= 0.01):
        raise ValueError(f"timestep must be in (0, 0.01] s, got {timestep!r}")
    gravity = np.asarray(gravity, dtype=float)
    if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
        raise ValueError(f"gravity must be a finite (3,) vector in m/s^2, got {gravity!r}")
    lumped = mass_model == "lumped"
    knee_mass = 0.5 * params.m_b if knee_mass is None else float(knee_mass)
    if not knee_mass > 0:
        raise ValueError(f"knee_mass must be positive, got {knee_mass!r}")

    # Stops that keep the design in its working assembly mode (falcon_twin.model.stops); the
    # home is the given design's (workspace.home_position), within those stops.
    given = params
    params = working_stops(given).params
    pose = home_pose(params, workspace.home_position(given) if home is None else home)
    legs = leg_geometry(params, pose)
    p = pose.xyz
    plate_r = plate_radius(params)

    spec = mujoco.MjSpec()
    spec.modelname = f"falcon_{params.name}{'_probe' if probe else ''}"
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    opt = spec.option
    opt.timestep = float(timestep)
    opt.integrator = INTEGRATORS[integrator]  # NOTES: implicitfast
    opt.solver = mujoco.mjtSolver.mjSOL_NEWTON  # NOTES: PGS hits its iteration cap
    opt.gravity = gravity  # thesis 3.4 assumption 1: gravity along -Z by default
    # contact: only the explicit pairs below (plate with platform and rods); every geom has
    # contype = conaffinity = 0, so no other pair is ever tested
    opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND  # one island anyway: ~10% faster
    world = spec.worldbody
    world.add_light(pos=[0.0, 0.0, 1.0], dir=[0.0, 0.0, -1.0], diffuse=[0.7, 0.7, 0.7])
    world.add_geom(
        name=names.BASE_PLATE, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[plate_r, 0.004, 0.0],
        pos=[0.0, 0.0, PLATE_TOP - 0.004], rgba=[0.6, 0.6, 0.6, 1.0], contype=0, conaffinity=0,
    )

    act = motor.actuator_parameters(params)
    qpos: list[float] = []
    for i, leg in zip(names.LEGS, legs, strict=True):
        k = i - 1
        th1, th2, th3 = pose.theta1[k], pose.theta2[k], pose.theta3[k]
        # Motor housing on the base, along the motor axis.
        _capsule(world, leg.O - 0.012 * leg.v, leg.O + 0.012 * leg.v, 0.010, _KNEE_RGBA)

        crank = world.add_body(name=names.crank(i), pos=leg.O)
        crank.add_joint(
            name=names.motor_joint(i), type=mujoco.mjtJoint.mjJNT_HINGE, axis=-leg.v,
            ref=th1, range=params.theta1_range,
            armature=motor.joint_armature(params),  # I_m n^2 (ERRATA, dynamics)
            damping=motor.joint_damping(params),  # c_d n^2 (ERRATA, dynamics)
            frictionloss=0.0 if lumped else motor.joint_frictionloss(params),
        )
        if lumped:  # link a uniform plus m_b at the knee (thesis 3.4, eq 35)
            m = params.m_a + params.m_b
            xc = (0.5 * params.m_a + params.m_b) * params.a / m
            I_axis = params.a**2 * (params.m_a / 3.0 + params.m_b)  # eq 35 without I_m
            perp = I_axis - m * xc**2
            I = perp * np.eye(3) + (1e-3 * perp - perp) * np.outer(leg.e1, leg.e1)
            _set_inertial(crank, m, xc * leg.e1, np.array(
                [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))
        else:
            _set_inertial(crank, params.m_a, 0.5 * params.a * leg.e1,
                          _rod_inertia(params.m_a, params.a, leg.e1, _ROD_RADIUS))
        _capsule(crank, np.zeros(3), params.a * leg.e1, 0.006, _CRANK_RGBA)

        knee = crank.add_body(name=names.knee(i), pos=leg.B - leg.O)
        knee.add_joint(
            name=names.knee_joint(i), type=mujoco.mjtJoint.mjJNT_HINGE, axis=-leg.v,
            ref=float(kinematics.wrap_angle(th2 - th1)), range=params.theta2_rel_range,
        )
        arm = leg.C - leg.B
        if lumped:  # massless in thesis 3.4; its children carry the inertia of its motion
            _set_aux(knee)
        else:
            _set_inertial(knee, knee_mass, 0.5 * arm,
                          _rod_inertia(knee_mass, 2.0 * params.d, leg.e2, 0.5 * params.d))
        _capsule(knee, np.zeros(3), arm, 0.005, _KNEE_RGBA)
        _capsule(knee, arm - params.d * leg.v, arm + params.d * leg.v, 0.004, _KNEE_RGBA)

        qpos += [th1, float(kinematics.wrap_angle(th2 - th1))]
        for which, base, end in zip(names.RODS, leg.rod_base, leg.rod_end, strict=True):
            rod = knee.add_body(name=names.rod(i, which), pos=base - leg.B)
            # one stop per parallelogram: the loops hold rod b parallel to rod a, and a second,
            # redundant limit row fights the loops at the stop (misfit 1.9e-5 m at impact)
            rod.add_joint(
                name=names.rod_joint(i, which), type=mujoco.mjtJoint.mjJNT_HINGE, axis=leg.n,
                ref=th3, **(dict(range=params.theta3_range) if which == names.RODS[0]
                            else dict(limited=mujoco.mjtLimited.mjLIMITED_FALSE)),
            )
            if lumped:  # half of the rod's mass at its end E (thesis 3.4, assumption 2)
                i_pt = _AUX_INERTIA
                _set_inertial(rod, 0.5 * params.m_b, end - base,
                              np.array([i_pt, i_pt, i_pt, 0.0, 0.0, 0.0]))
            else:
                _set_inertial(rod, params.m_b, 0.5 * (end - base),
                              _rod_inertia(params.m_b, params.b, leg.rod_dir, _ROD_RADIUS))
            _capsule(rod, np.zeros(3), end - base, _ROD_RADIUS, _ROD_RGBA,
                     name=names.rod_geom(i, which))
            rod.add_site(name=names.rod_end_site(i, which), pos=end - base, size=[0.002, 0, 0])
            qpos.append(th3)

    plat = world.add_body(name=names.PLATFORM, pos=p)
    plat.add_freejoint(name=names.PLATFORM_JOINT)
    qpos += [*p, 1.0, 0.0, 0.0, 0.0]
    m_plat = params.m_c  # lumped: with the rods' lower halves at E, m_p = 3 m_b + m_c (eq 37)
    rad = max(params.c, 0.01)
    _set_inertial(plat, m_plat, np.zeros(3), np.array(
        [m_plat * rad**2 / 4, m_plat * rad**2 / 4, m_plat * rad**2 / 2, 0.0, 0.0, 0.0]))
    plat.add_geom(
        name=names.PLATFORM_GEOM,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[rad, 0.003, 0.0], rgba=_PLATFORM_RGBA,
        contype=0, conaffinity=0, group=1,
    )
    for i, leg in zip(names.LEGS, legs, strict=True):
        for which, off in zip(names.RODS, leg.platform_offset, strict=True):
            plat.add_site(name=names.platform_site(i, which), pos=off, size=[0.002, 0, 0])
        _capsule(plat, np.zeros(3), 0.5 * (leg.platform_offset[0] + leg.platform_offset[1]),
                 0.003, _PLATFORM_RGBA)
        _capsule(plat, leg.platform_offset[0], leg.platform_offset[1], 0.003, _PLATFORM_RGBA)

    if probe:
        body = plat.add_body(name=names.PROBE)
        for jname, axis in zip(names.PROBE_JOINTS, np.eye(3)[:2], strict=True):
            body.add_joint(
                name=jname, type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis,
                range=[-_PROBE_RANGE, _PROBE_RANGE], damping=_PROBE_DAMPING,
            )
        L = params.probe_length
        _set_inertial(body, params.probe_mass, [0.0, 0.0, 0.5 * L],
                      _rod_inertia(params.probe_mass, L, _Z, 0.01))
        _capsule(body, np.zeros(3), [0.0, 0.0, L], 0.01, [0.9, 0.9, 0.95, 1.0])
        qpos += [0.0, 0.0]

    if loops:
        for i in names.LEGS:
            for which in names.RODS:
                eq = spec.add_equality(
                    name=names.loop(i, which), type=mujoco.mjtEq.mjEQ_CONNECT,
                    objtype=mujoco.mjtObj.mjOBJ_SITE,
                    name1=names.rod_end_site(i, which), name2=names.platform_site(i, which),
                )
                eq.solref = [2.0 * timestep, EQ_DAMPRATIO]  # NOTES: 2 x timestep
                eq.solimp = list(EQ_SOLIMP)

    for j in spec.joints:  # stops that behave like stops (<= 1 deg past them at impact)
        if j.type == mujoco.mjtJoint.mjJNT_HINGE:
            j.solref_limit = [2.0 * timestep, LIMIT_DAMPRATIO]
            j.solimp_limit = list(LIMIT_SOLIMP)
    # The base plate stops the platform and rod a of every parallelogram (frictionless; rod b
    # runs parallel 2d beside it: its pairs cost 6 % of the step and the plate's radius keeps
    # every rod clear of it within the stops anyway)
    for i in names.LEGS:
        for geom in (names.rod_geom(i, names.RODS[0]),
                     *((names.PLATFORM_GEOM,) if i == names.LEGS[0] else ())):
            spec.add_pair(geomname1=names.BASE_PLATE, geomname2=geom, condim=1,
                          solref=[2.0 * timestep, LIMIT_DAMPRATIO], solimp=list(LIMIT_SOLIMP))

    for i in names.LEGS:
        a = spec.add_actuator(
            name=names.actuator(i), trntype=mujoco.mjtTrn.mjTRN_JOINT,
            target=names.motor_joint(i),
        )
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        a.gainprm[0] = act.gain  # V_s k_t / R (thesis 5.2, falcon_twin.motor)
        a.biasprm[2] = act.bias_velocity  # back-EMF, -k_t^2 / R (thesis 5.2)
        a.gear[0] = act.gear  # cable ratio: actuator velocity is the motor shaft speed
        a.ctrlrange = [-1.0, 1.0]  # PWM duty
        a.forcerange = [-act.force_limit, act.force_limit]  # current limit, k_t i_max

    key = spec.add_key(name=names.HOME_KEY)
    key.qpos = qpos
    key.ctrl = [0.0, 0.0, 0.0]

    _verify(spec, params, probe, loops)
    return spec


@functools.lru_cache(maxsize=64)
def plate_radius(params: FalconParams) -> float:
    """Radius (m) of the base plate: ``r + 20 mm``, or less where a rod passes below
    :data:`PLATE_TOP` in some configuration within ``params``' stops (a sample within them
    widened by 1 deg, and forward geometry at the crank stops' corners and at random crank
    angles; the platform in front of the plate): then that point's distance from the axis,
    minus the rod's radius and a 2 mm clearance. The plate stops the platform, never a rod
    within the stops."""
    radius = params.r + 0.02
    pts = _sample(_widened(params, np.deg2rad(1.0)))
    # the corners of the crank stops and random crank angles within them, by forward geometry
    lo, hi = params.theta1_range
    th = np.random.default_rng(0).uniform(lo, hi, (400, 3))
    th[:8] = np.array([[(lo, hi)[(k >> j) & 1] for j in range(3)] for k in range(8)])
    fk = kinematics.forward(params, th)
    pts = np.concatenate([pts, fk.xyz[fk.converged]])
    pts = pts[(pts[:, 2] > PLATE_TOP) & kinematics.inverse(params, pts).reachable]
    if len(pts) == 0:
        return radius
    ik = kinematics.inverse(params, pts)
    low = PLATE_TOP + _ROD_RADIUS + _PLATE_CLEARANCE
    for k, phi in enumerate(params.phi):
        u = np.array([np.cos(phi), np.sin(phi), 0.0])  # eq 8
        v = np.array([-np.sin(phi), np.cos(phi), 0.0])  # eq 8
        th1, th2, th3 = ik.theta1[:, k, None], ik.theta2[:, k, None], ik.theta3[:, k, None]
        e1 = np.cos(th1) * u + np.sin(th1) * _Z  # eqs 5, 7
        e2 = np.cos(th2) * u + np.sin(th2) * _Z  # eqs 5, 7
        C = params.r * u - params.pv0 * v + params.a * e1 + 2.0 * params.d * e2  # eqs 5-8
        rod = params.b * (np.sin(th3) * e2 + np.cos(th3) * v)  # eqs 5-7
        for side in (1.0, -1.0):
            q0 = C + side * params.d * v  # rod axis q0 + t rod, t in [0, 1]
            # candidates: both ends, the crossing of z = low, the point nearest the axis
            with np.errstate(divide="ignore", invalid="ignore"):
                t_cross = (low - q0[:, 2]) / rod[:, 2]
                t_near = -np.einsum("ij,ij->i", q0[:, :2], rod[:, :2]) / np.einsum(
                    "ij,ij->i", rod[:, :2], rod[:, :2])
            t = np.clip(np.nan_to_num(np.stack([0 * t_cross, 1 + 0 * t_cross, t_cross,
                                                t_near], axis=-1)), 0.0, 1.0)
            q = q0[:, None] + t[..., None] * rod[:, None]  # (N, 4, 3)
            below = q[..., 2] <= low + 1e-9
            if below.any():
                rho = np.hypot(q[..., 0], q[..., 1])[below].min()
                radius = min(radius, rho - _ROD_RADIUS - _PLATE_CLEARANCE)
    return max(radius, 0.0)


def _verify(spec: mujoco.MjSpec, params: FalconParams, probe: bool, loops: bool) -> None:
    """Compile once and check the loops close at ``home`` and leave the expected mobility."""
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HOME_KEY).id)
    mujoco.mj_forward(model, data)
    if not np.allclose(data.qpos, model.qpos0, rtol=0, atol=1e-12):
        raise RuntimeError("internal: keyframe home differs from qpos0")
    if not loops:
        return
    misfit = loop_misfit(model, data)
    if misfit > CLOSURE_TOL:
        raise AssemblyError(
            f"the loops do not close at home: misfit {misfit:.3g} m > {CLOSURE_TOL} m "
            f"(parameters a={params.a}, b={params.b}, d={params.d})"
        )
    expected = 5 if probe else 3
    dof = mobility(model, data)
    if dof != expected:
        raise AssemblyError(
            f"the assembled model has {dof} DOF at home instead of {expected}: the loops are "
            f"degenerate for d={params.d:.4g} m, b={params.b:.4g} m"
        )


def compile_model(params: FalconParams, **kwargs) -> mujoco.MjModel:
    """``build(params, **kwargs).compile()``."""
    return build(params, **kwargs).compile()

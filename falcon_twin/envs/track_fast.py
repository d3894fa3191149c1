"""The compiled path of ``FalconTwin/Track-v0`` for ``n`` robots at once.

:class:`TrackRobots` steps ``n`` robots of one :class:`~falcon_twin.plant.batch.BatchPlant`
and computes, per robot and step, what :class:`~falcon_twin.envs.track_v0.TrackEnv`'s plain
path computes through :class:`~falcon_twin.backends.sim.SimBackend`: the encoder velocity
estimate (counts differentiated over ``velocity_window``), the angles from the counts, the
platform position by forward geometry warm-started at the previous one (the compiled Newton
:func:`falcon_twin.control.kernels.track`, which returns the floats of
:meth:`falcon_twin.pointkin.PointKinematics.track`; the batch
:func:`falcon_twin.kinematics.forward` stays the fallback when it fails, as in
:class:`~falcon_twin.control.controller.PlatformEstimator`), the reference, the reward and the
observation. ``TrackEnv`` (one robot) and :class:`~falcon_twin.envs.track_vec.TrackVecEnv`
(``n`` robots) both run on it; ``tests/test_envs_vec.py`` replays episodes recorded on the plain
path and compares observations and rewards.

The reference of an episode is drawn from the robot's generator by
:class:`~falcon_twin.envs.references_fast.FastReferences` (the draws, references and values of
:func:`falcon_twin.envs.references.make_reference`, compiled) and sampled at the step times
``k control_period`` in blocks (32 steps when the episode starts, then twice as many each time
the robot reaches the end of what is sampled; a sampled trajectory equals its per-step calls
exactly); the kernel reads the table. A reset is the draw (the usable check compiled: most
of it) and one compiled call for the homing (MuJoCo's keyframe reset through ctypes), the
first rows of the reference and the first observation.

``n`` robots step in one parallel loop (``_steps``): a thread runs a robot's period
(:func:`~falcon_twin.plant.batch.robot_period`) and then its ``_finish_one`` (the function
a lone robot's ``_finish`` runs), or, for a robot that :meth:`TrackRobots.step` resets, the
usable check of its first draw and its start, then ``_after`` (the time limit, a reset
robot's zero reward, whether the episode ended, the info's time and reference point). The
draws are made before the loop, by one compiled call for all the robots reset
(:func:`~falcon_twin.envs.references_fast.draw_kinds`: the family of ``"mixed"`` and an
ellipse or random reference, on each generator's own PCG64 state); a point-to-point draw
takes a few calls (its cube roots are NumPy's), a generator of another bit generator NumPy's
draws.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import prange

from falcon_twin import kinematics, workspace
from falcon_twin.control import kernels
from falcon_twin.control.controller import PlatformEstimator
from falcon_twin.envs import tracking
from falcon_twin.envs.references import FAMILIES
from falcon_twin.envs.references_fast import (
    _KIND,
    FastReferences,
    FastUsable,
    _check,
    _evaluate,
    draw_kinds,
    make_grid,
    state_address,
)
from falcon_twin.plant import fast
from falcon_twin.plant.batch import BatchPlant, robot_home, robot_period

__all__ = ["TrackRobots", "FastUsable", "FAST_BACKEND_KWARGS", "REWARD_KEYS"]

#: the reward terms of Track-v0's ``info`` after a step (falcon_twin.envs.tracking.outcome)
REWARD_KEYS = ("reward_error", "reward_effort", "reward_termination")

#: SimBackend keywords the compiled path runs as SimBackend does (others take the plain path)
FAST_BACKEND_KWARGS = ("encoder", "pwm", "mass_model", "probe", "home", "timestep",
                       "integrator", "model_kwargs", "velocity_window")
_PLANT_KWARGS = ("mass_model", "probe", "home", "timestep", "integrator", "model_kwargs")
_FIRST_BLOCK = 32  # reference rows sampled when an episode starts
_FAMILY_CODE = {**_KIND, tracking.MIXED: -1}  # draw_kinds' kinds (-1: draw the family)
#: the float keys of Track-v0's info, one robot's value a float: the rows of
#: TrackRobots.info_scalars (6, n); the last three are TrackRobots.reward_terms
INFO_SCALARS = ("time", "error", "error_estimated", *REWARD_KEYS)
#: ... and those whose value is a point (3,) m: TrackRobots.info_vectors (2, n, 3)
INFO_VECTORS = ("platform_xyz", "x_ref")
#: the task's reward terms and ends (falcon_twin.envs.tracking.outcome), compiled
_outcome = numba.njit(cache=True, nogil=True)(tracking.outcome)


@numba.njit(cache=True, nogil=True)
def _finish_one(r, k, counts, hist, window, dt, cpr, home_theta1, kin, xyz_est, fk_ok, ref_x,
                ref_v, plant_out, a, settings, obs_low, obs_high, theta1, theta1_dot, x_true,
                obs, reward, terminated, truncated, error, error_est, terms, scratch):
    # After the physics of one control period, robot r: what TrackEnv.step computes
    # (SimBackend._step/_read, PlatformEstimator.update, the task's outcome, the observation);
    # terms (n, 3): reward_error, reward_effort, reward_termination. Compiled once, serial:
    # the lone env and the batch's threads run this same function (robot i of a batch equals
    # a lone Track-v0 bit for bit)
    max_error, error_scale, effort_weight, worst, n_steps = (
        settings[0], settings[1], settings[2], settings[3], settings[4])
    size = hist.shape[1]
    kr = k[r]
    failed = plant_out[r, fast.OUT_BAD] > 0
    if not failed:
        for i in range(3):
            if not (math.isfinite(plant_out[r, fast.OUT_XYZ + i])):
                failed = True
    th = scratch[r, 0:3]
    if not failed:
        slot = kr % size
        for i in range(3):
            hist[r, slot, i] = counts[r, i]
        w = min(kr, window)  # SimBackend._estimate_velocity
        old = (kr - w) % size
        for i in range(3):
            th[i] = home_theta1[i] + counts[r, i] / cpr
            dc = hist[r, slot, i] - hist[r, old, i]
            theta1_dot[r, i] = dc / (w * dt * cpr)
            theta1[r, i] = th[i]
            x_true[r, i] = plant_out[r, fast.OUT_XYZ + i]
        guess = scratch[r, 3:6]
        guess[:] = xyz_est[r]
        ok = kernels.track(kin, th, guess, scratch[r, 6:15].reshape((3, 3)), 1e-12, 8)
        fk_ok[r] = ok
        if ok:
            xyz_est[r] = guess
    else:
        fk_ok[r] = True  # the last estimate stands
    d = scratch[r, 33:36]
    for i in range(3):
        d[i] = x_true[r, i] - ref_x[r, kr, i]
    error[r] = math.sqrt(np.dot(d, d))  # as np.linalg.norm (BLAS dot)
    for i in range(3):
        d[i] = xyz_est[r, i] - ref_x[r, kr, i]
    error_est[r] = math.sqrt(np.dot(d, d))
    rew, terms[0, r], terms[1, r], terms[2, r], terminated[r], truncated[r] = _outcome(
        error[r], failed, kr, a[r, 0], a[r, 1], a[r, 2], max_error, error_scale,
        effort_weight, worst, n_steps)
    reward[r] = rew
    for i in range(3):
        obs[r, i] = min(max(theta1[r, i], obs_low[i]), obs_high[i])
        obs[r, 3 + i] = min(max(theta1_dot[r, i], obs_low[3 + i]), obs_high[3 + i])
        obs[r, 6 + i] = min(max(xyz_est[r, i], obs_low[6 + i]), obs_high[6 + i])
        obs[r, 9 + i] = min(max(ref_x[r, kr, i], obs_low[9 + i]), obs_high[9 + i])
        obs[r, 12 + i] = min(max(ref_v[r, kr, i], obs_low[12 + i]), obs_high[12 + i])


@numba.njit(cache=True, nogil=True)
def _after(r, stepped, k, dt, max_steps, ref_x, reward, terms, terminated, truncated, ended,
           time_s, x_ref_now):
    # the end of a step of robot r, stepped (a period) or reset within the step (NEXT_STEP):
    # the time limit (gym.make's TimeLimit: truncated once k reaches max_steps > 0); a reset
    # robot has no reward and no end of its own; whether its episode ended; the info's time
    # (s) and reference point
    kr = k[r]
    if stepped:
        if max_steps > 0 and kr >= max_steps:
            truncated[r] = True
    else:
        reward[r] = 0.0
        for i in range(3):
            terms[i, r] = 0.0
        terminated[r] = False
        truncated[r] = False
    ended[r] = terminated[r] or truncated[r]
    time_s[r] = kr * dt
    for i in range(3):
        x_ref_now[r, i] = ref_x[r, kr, i]


@numba.njit(cache=True, nogil=True)
def _after_all(active, resetting, k, dt, max_steps, ref_x, reward, terms, terminated,
               truncated, ended, time_s, x_ref_now):
    # _after of every robot of active (stepped) or resetting, serially
    for r in range(active.shape[0]):
        if active[r] or resetting[r]:
            _after(r, active[r], k, dt, max_steps, ref_x, reward, terms, terminated, truncated,
                   ended, time_s, x_ref_now)


@numba.njit(cache=True, nogil=True)
def _finish(active, k, counts, hist, window, dt, cpr, home_theta1, kin, xyz_est, fk_ok,
            ref_x, ref_v, plant_out, a, settings, obs_low, obs_high, theta1, theta1_dot,
            x_true, obs, reward, terminated, truncated, error, error_est, terms, scratch):
    # _finish_one of every active robot, serially (the lone env's path)
    for r in range(active.shape[0]):
        if active[r]:
            _finish_one(r, k, counts, hist, window, dt, cpr, home_theta1, kin, xyz_est, fk_ok,
                        ref_x, ref_v, plant_out, a, settings, obs_low, obs_high, theta1,
                        theta1_dot, x_true, obs, reward, terminated, truncated, error,
                        error_est, terms, scratch)


@numba.njit(cache=False, nogil=True)  # robot_home calls C through ctypes pointers
def _start(r, model_ptr, data_ptrs, key, key_time, ctrl, qpos, duty, time, counts, angle,
           direction, last_edge, kind, spec, first_grid, ref_x, ref_v, filled, platform_qpos,
           start, home_theta1, obs_low, obs_high, hist, k, xyz_est, theta1, theta1_dot, x_true,
           obs, error, error_est):
    # a new episode of robot r whose reference (kind, spec) passed the usable check: homing
    # (BatchPlant's robot_home), the reference at the first step times (first_grid, as
    # TrackRobots._sample), the episode's state and first observation (_restart)
    robot_home(r, model_ptr, data_ptrs, key, key_time, ctrl, duty, time, counts, angle,
               direction, last_edge)
    m = first_grid.shape[0]
    _evaluate(kind, spec, first_grid, ref_x[r, :m], ref_v[r, :m])
    filled[r] = m
    _restart(r, qpos[r], platform_qpos, start, home_theta1, ref_x, ref_v, obs_low, obs_high,
             hist, k, xyz_est, theta1, theta1_dot, x_true, obs, error, error_est)


def _steps(threads, chunksize, model_ptr, data_ptrs, active, nstep, timestep, kind, index,
           config, duty, time, ctrl, qpos, qvel, site_xpos, warnings, counts, angle, direction,
           last_edge, out, k, hist, window, dt, cpr, home_theta1, kin, xyz_est, fk_ok, ref_x,
           ref_v, a, settings, obs_low, obs_high, theta1, theta1_dot, x_true, obs, reward,
           terminated, truncated, error, error_est, terms, scratch, resetting, reset_ok, kinds,
           specs, check_grid, lim, usable_kin, margin, mode_sign, check_x, check_v, key,
           key_time, first_grid, filled, platform_qpos, start, max_steps, ended, time_s,
           x_ref_now):
    # the batch's step in one parallel loop: each thread runs, robot after robot, the
    # physics of a control period (BatchPlant's robot_period) and then _finish_one for the
    # robots of `active`, and the reset of the robots of `resetting` (the usable check of
    # their first draw, specs[r]: reset_ok[r]; when it passed, _start); then _after of both.
    # threads (0: numba's current count) and chunksize hold for this loop only (numba keeps
    # both per calling thread; set here, they cost no Python call)
    old_threads = numba.get_num_threads()
    if threads > 0:
        numba.set_num_threads(threads)
    old_chunksize = numba.set_parallel_chunksize(chunksize)
    for j in prange(len(data_ptrs)):
        r = np.int64(j)  # a typed List takes a signed index
        if active[r]:
            robot_period(r, model_ptr, data_ptrs, nstep, timestep, kind, index, config, duty,
                         time, ctrl, qpos, qvel, site_xpos, warnings, counts, angle, direction,
                         last_edge, out)
            _finish_one(r, k, counts, hist, window, dt, cpr, home_theta1, kin, xyz_est, fk_ok,
                        ref_x, ref_v, out, a, settings, obs_low, obs_high, theta1, theta1_dot,
                        x_true, obs, reward, terminated, truncated, error, error_est, terms,
                        scratch)
            _after(r, True, k, dt, max_steps, ref_x, reward, terms, terminated, truncated,
                   ended, time_s, x_ref_now)
        elif resetting[r]:
            ok = _check(kinds[r], specs[r], check_grid, lim, usable_kin, margin, mode_sign,
                        check_x[r], check_v[r])
            reset_ok[r] = ok
            if ok:
                _start(r, model_ptr, data_ptrs, key, key_time, ctrl, qpos, duty, time, counts,
                       angle, direction, last_edge, kinds[r], specs[r], first_grid, ref_x,
                       ref_v, filled, platform_qpos, start, home_theta1, obs_low, obs_high,
                       hist, k, xyz_est, theta1, theta1_dot, x_true, obs, error, error_est)
                _after(r, False, k, dt, max_steps, ref_x, reward, terms, terminated,
                       truncated, ended, time_s, x_ref_now)
    numba.set_parallel_chunksize(old_chunksize)
    numba.set_num_threads(old_threads)


# calls C through ctypes pointers (robot_period): not cached on disk
_steps_parallel = numba.njit(parallel=True, cache=False, nogil=True)(_steps)
_steps_serial = numba.njit(cache=False, nogil=True)(_steps)


@numba.njit(cache=True)
def _prepare(actions, action, duty, duty_limit, active, k, filled):
    # before a period: the actions clipped to [-1, 1] (TrackEnv.step), the duty a * limit
    # clipped to +-1 (Command.pwm(...).clipped(1.0)), the step counters of the active robots
    # advanced; True when one of them needs reference rows beyond those sampled
    short = False
    for r in range(active.shape[0]):
        if not active[r]:
            continue
        for i in range(3):
            v = min(max(actions[r, i], -1.0), 1.0)
            action[r, i] = v
            duty[r, i] = min(max(v * duty_limit, -1.0), 1.0)
        k[r] += 1
        if k[r] >= filled[r]:
            short = True
    return short


@numba.njit(cache=True)
def _restart(r, qpos, platform_qpos, start, home_theta1, ref_x, ref_v, obs_low, obs_high,
             hist, k, xyz_est, theta1, theta1_dot, x_true, obs, error, error_est):
    # robot r after homing, its reference sampled: the state of a new episode (counts 0, the
    # estimate after homing), the first observation (np.clip of the concatenated values) and
    # the errors (as np.linalg.norm, BLAS dot)
    hist[r] = 0
    k[r] = 0
    d = np.empty(3)
    for i in range(3):
        xyz_est[r, i] = start[i]
        theta1[r, i] = home_theta1[i]
        theta1_dot[r, i] = 0.0
        x_true[r, i] = qpos[platform_qpos + i]
    for i in range(3):
        obs[r, i] = min(max(theta1[r, i], obs_low[i]), obs_high[i])
        obs[r, 3 + i] = min(max(0.0, obs_low[3 + i]), obs_high[3 + i])
        obs[r, 6 + i] = min(max(start[i], obs_low[6 + i]), obs_high[6 + i])
        obs[r, 9 + i] = min(max(ref_x[r, 0, i], obs_low[9 + i]), obs_high[9 + i])
        obs[r, 12 + i] = min(max(ref_v[r, 0, i], obs_low[12 + i]), obs_high[12 + i])
    for i in range(3):
        d[i] = x_true[r, i] - ref_x[r, 0, i]
    error[r] = math.sqrt(np.dot(d, d))
    for i in range(3):
        d[i] = start[i] - ref_x[r, 0, i]
    error_est[r] = math.sqrt(np.dot(d, d))


class TrackRobots:
    """``n`` Track-v0 robots (see the module docstring); ``settings`` is a
    :class:`~falcon_twin.envs.track_v0.TrackSettings`. Arrays are ``(n, ...)``; after
    :meth:`step`, :attr:`obs` ``(n, 15)`` float32, :attr:`reward`, :attr:`terminated`,
    :attr:`truncated`, :attr:`ended` (either), :attr:`error` (m, true),
    :attr:`error_estimated` (m), :attr:`x_true` ``(n, 3)`` m, :attr:`x_ref_now` ``(n, 3)`` m
    (the reference at the step's end), :attr:`time_s` s, :attr:`reward_terms` ``(3, n)``
    (:data:`REWARD_KEYS`) and :attr:`k` (steps since reset) hold the results of the stepped
    robots. The float results of Track-v0's ``info`` are rows of two blocks,
    :attr:`info_scalars` ``(6, n)`` (:data:`INFO_SCALARS`) and :attr:`info_vectors`
    ``(2, n, 3)`` (:data:`INFO_VECTORS`), so a vector env copies them at once.
    ``max_steps`` > 0: a robot is also truncated when ``k`` reaches it (``TimeLimit``)."""

    def __init__(self, settings, n: int, *, parallel: bool | None = None,
                 threads: int | None = None, chunksize: int = 0, max_steps: int = 0) -> None:
        s = settings
        kw = dict(s.backend_kwargs)
        unknown = sorted(set(kw) - set(FAST_BACKEND_KWARGS))
        if unknown:
            raise ValueError(f"the compiled Track path does not run backend keywords "
                             f"{unknown}; it runs {list(FAST_BACKEND_KWARGS)}")
        self.settings, self.n = s, int(n)
        self.threads, self.chunksize = threads, int(chunksize)
        self._threads = 0 if threads is None else int(threads)  # 0: numba's current count
        p = s.params
        timestep = float(kw.get("timestep", 0.001))
        ratio = s.control_period / timestep
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"control_period ({s.control_period!r} s) must be a whole "
                             f"multiple of the timestep ({timestep!r} s)")
        window_s = float(kw.get("velocity_window", 0.01))
        if not window_s >= s.control_period:
            raise ValueError(f"velocity_window must be at least one control period "
                             f"({s.control_period} s), got {window_s!r}")
        self.substeps = int(round(ratio))
        self.window = max(1, int(round(window_s / s.control_period)))
        self.plant = BatchPlant(p, self.n, encoder=kw.get("encoder", "auto"),
                                pwm=kw.get("pwm", "ideal"), parallel=parallel,
                                **{key: kw[key] for key in _PLANT_KWARGS if key in kw})
        if parallel is None:
            parallel = self.n > 1
        # n > 1: physics and _finish_one per robot in one loop (parallel unless told not to);
        # one robot: its period directly (BatchPlant) and _finish
        self._steps = _steps_parallel if parallel else _steps_serial
        self.cpr = float(p.counts_per_radian)
        self.kin = kernels.pack_kinematics(p)
        self.usable = FastUsable(p)
        self.home_theta1 = self.plant.home_theta1.copy()
        # The estimate after homing: counts 0, so always the same (PlatformEstimator from
        # the workspace home, one update at the home angles)
        est = PlatformEstimator(p, workspace.home_position(p))
        self.start = est.update(self.home_theta1 + np.zeros(3) / self.cpr)
        # the references, drawn and evaluated compiled; the step times' grid up to n_steps
        self.draws = FastReferences(p, s.duration, self.start, self.usable)
        self.step_grid = make_grid(np.arange(0, s.n_steps + 1) * s.control_period, s.duration)
        self._settings = np.array([s.max_error, s.error_scale, s.effort_weight, s.worst,
                                   s.n_steps], dtype=float)
        n = self.n
        self._allocate(max(s.n_steps + 1, _FIRST_BLOCK))  # reset_robot never grows it
        self.filled = np.zeros(n, dtype=np.int64)  # table rows sampled per robot
        self.hist = np.zeros((n, self.window + 1, 3), dtype=np.int64)
        self.k = np.zeros(n, dtype=np.int64)
        self.xyz_est = np.tile(self.start, (n, 1))
        self.fk_ok = np.ones(n, dtype=bool)
        self.theta1 = np.tile(self.home_theta1, (n, 1))
        self.theta1_dot = np.zeros((n, 3))
        self.obs = np.zeros((n, 15), dtype=np.float32)
        self.reward = np.zeros(n)
        self.terminated = np.zeros(n, dtype=bool)
        self.truncated = np.zeros(n, dtype=bool)
        self.ended = np.zeros(n, dtype=bool)
        self.max_steps = int(max_steps)
        # the info's floats in two blocks (INFO_SCALARS, INFO_VECTORS), so that a vector env
        # copies them at once
        self.info_scalars = np.zeros((len(INFO_SCALARS), n))
        self.info_vectors = np.zeros((len(INFO_VECTORS), n, 3))
        self.time_s, self.error, self.error_estimated = self.info_scalars[:3]
        self.reward_terms = self.info_scalars[3:]  # (3, n), REWARD_KEYS
        self.x_true, self.x_ref_now = self.info_vectors
        self.action = np.zeros((n, 3))
        self.references = [None] * n
        self.families = np.full(n, None, dtype=object)
        self._scratch = np.zeros((n, 36))
        self._all = np.ones(n, dtype=bool)
        # resets within a step (step's `resets`): the first draw of each, checked and started
        # in the batch kernel
        d = self.draws
        self._resetting = np.zeros(n, dtype=bool)
        self._draw_here = np.zeros(n, dtype=bool)  # draws by draw_kinds
        self._states = np.zeros(n, dtype=np.int64)  # state_address of each robot's generator
        self._rng_of = [None] * n  # the generator of that address (kept alive)
        self._reset_ok = np.zeros(n, dtype=bool)
        self._kinds = np.zeros(n, dtype=np.int64)
        self._specs = np.zeros((n, d.spec_size))
        self._check_x = np.empty((n, len(d.check_grid), 3))
        self._check_v = np.empty((n, len(d.check_grid), 3))
        # the step times of an episode's first _FIRST_BLOCK rows (_sample from row 0)
        if _FIRST_BLOCK <= len(self.step_grid):
            self._first_grid = self.step_grid[:_FIRST_BLOCK]
        else:
            self._first_grid = make_grid(np.arange(0, _FIRST_BLOCK) * s.control_period,
                                         s.duration)

    # -- per robot ------------------------------------------------------------------------
    def reset_robot(self, r: int, rng: np.random.Generator, family: str):
        """Home robot ``r``, draw its reference from ``rng`` (``family`` of
        :data:`~falcon_twin.envs.references.FAMILIES` or ``"mixed"``) and return its first
        observation (15,) float32."""
        family = self.settings.episode_family(rng, family)
        ref = self.draws.draw(family, rng)  # make_reference(family, ..., start=self.start)
        self._begin(r, family, ref)
        return self.obs[r]

    # -- all robots -----------------------------------------------------------------------
    def step(self, actions, active=None, resets=None) -> None:
        """One control period of every robot (or of the boolean mask ``active`` ``(n,)``)
        with ``actions`` ``(n, 3)`` in [-1, 1] (clipped); the results land in the arrays.
        ``resets``: robots outside ``active`` to reset in the same call, ``(r, rng, family)``
        each as :meth:`reset_robot` takes them (their first observations land in
        :attr:`obs`); the draws are made here, their usable checks and the new episodes'
        starts run in the batch kernel beside the other robots' physics."""
        act = self._all if active is None else active
        plant = self.plant
        if _prepare(np.asarray(actions, dtype=float), self.action, plant.duty,
                    self.settings.duty_limit, act, self.k, self.filled):
            for r in np.flatnonzero((self.k >= self.filled) & act):
                self._sample(r, max(_FIRST_BLOCK, int(self.filled[r])))
        if plant.pwm != "ideal":
            plant.set_duty(self.action * self.settings.duty_limit)
        drawn = []
        try:
            if resets and self.n == 1:  # the lone robot is not stepped: reset it alone
                for r, rng, family in resets:
                    self.reset_robot(r, rng, family)
                    self._resetting[r] = True
            elif resets:
                drawn = self._draw(resets)
            self._compiled(act)
            d = self.draws
            for r, rng in drawn:
                kind = int(self._kinds[r])
                family = FAMILIES[kind]
                if self._reset_ok[r]:
                    spec = self._specs[r, :d.spec_sizes[kind]].copy()
                    self.references[r] = d.reference(family, spec, d.durations[kind])
                    self.families[r] = family
                else:  # the first draw left the usable workspace: the next draws, as draw does
                    self._begin(r, family, d.draw(family, rng, tried=1))
                    self._after(r, False)
        finally:
            if resets:
                self._resetting[:] = False
                self._draw_here[:] = False
        if not self.fk_ok.all():
            self._fallback(np.flatnonzero(~self.fk_ok & act))

    def info(self, r: int, rewards: bool = False) -> dict:
        """Track-v0's ``info`` of robot ``r`` (``time`` s, ``family``, ``error``,
        ``error_estimated`` m, ``platform_xyz``, ``x_ref`` m; with ``rewards``, after a step,
        the reward terms ``reward_error``, ``reward_effort``, ``reward_termination``)."""
        k = int(self.k[r])
        out = {"time": self.settings.time(k), "family": self.families[r],
               "error": float(self.error[r]), "error_estimated": float(self.error_estimated[r]),
               "platform_xyz": self.x_true[r].copy(), "x_ref": self.ref_x[r, k].copy()}
        if rewards:
            out.update(zip(REWARD_KEYS, (float(v) for v in self.reward_terms[:, r]),
                           strict=True))
        return out

    def _draw(self, resets) -> list:
        # the first draws of the robots reset within a step (reset_robot's): compiled for the
        # generators draw_kinds takes, point-to-point targets and other generators by NumPy;
        # the reference's kind and spec into _kinds, _specs; returns [(r, rng)]
        d, here, drawn = self.draws, self._draw_here, []
        for r, rng, family in resets:
            if self._rng_of[r] is not rng:
                self._rng_of[r], self._states[r] = rng, state_address(rng)
            code = _FAMILY_CODE.get(family)
            if code is None or self._states[r] == 0:  # NumPy's draws (or family's error)
                family = self.settings.episode_family(rng, family)
                spec, _ = d.spec(family, rng)
                self._kinds[r] = _KIND[family]
                self._specs[r, :len(spec)] = spec
            else:
                self._kinds[r] = code
                here[r] = True
            self._resetting[r] = True
            drawn.append((r, rng))
        if here.any():
            draw_kinds(self._states, here, self._kinds, d.start, d.home, self._specs)
            for r, rng in drawn:
                if here[r] and self._kinds[r] == _KIND["point_to_point"]:
                    spec, _ = d.spec("point_to_point", rng, int(self._states[r]))
                    self._specs[r, :len(spec)] = spec
        return drawn

    def _begin(self, r: int, family: str, ref) -> None:
        # a new episode of robot r on reference ref (usable): _start, compiled
        s, plant = self.settings, self.plant
        self.references[r], self.families[r] = ref, family
        pv = plant._views
        _start(np.int64(r), plant.model._address, plant._ptrs, plant._key, plant._key_time,
               pv[0], pv[1], plant.duty, plant.time, plant.counts, plant._angle,
               plant._direction, plant._last_edge, ref.kind, ref.spec, self._first_grid,
               self.ref_x, self.ref_v, self.filled, plant.index.platform_qpos, self.start,
               self.home_theta1, s.obs_low, s.obs_high, self.hist, self.k, self.xyz_est,
               self.theta1, self.theta1_dot, self.x_true, self.obs, self.error,
               self.error_estimated)
        self.time_s[r], self.x_ref_now[r] = 0.0, self.ref_x[r, 0]
        self.ended[r] = False

    def _after(self, r: int, stepped: bool) -> None:
        # _after of robot r alone (outside the kernel)
        _after(np.int64(r), stepped, self.k, self.settings.control_period, self.max_steps,
               self.ref_x, self.reward, self.reward_terms, self.terminated, self.truncated,
               self.ended, self.time_s, self.x_ref_now)

    def _compiled(self, act) -> None:
        s, plant = self.settings, self.plant
        if self.n == 1:  # one robot: no threads (10-20 us a call saved), no typed lists
            out = plant.advance(self.substeps, act)
            _finish(act, self.k, plant.counts, self.hist, self.window, s.control_period,
                    self.cpr, self.home_theta1, self.kin, self.xyz_est, self.fk_ok, self.ref_x,
                    self.ref_v, out, self.action, self._settings, s.obs_low, s.obs_high,
                    self.theta1, self.theta1_dot, self.x_true, self.obs, self.reward,
                    self.terminated, self.truncated, self.error, self.error_estimated,
                    self.reward_terms, self._scratch)
            _after_all(act, self._resetting, self.k, s.control_period, self.max_steps,
                       self.ref_x, self.reward, self.reward_terms, self.terminated,
                       self.truncated, self.ended, self.time_s, self.x_ref_now)
            return
        if self._tail is None:  # the kernel's arguments after the plant's (the same arrays)
            d, u = self.draws, self.usable
            self._tail = (
                self.k, self.hist, self.window, s.control_period, self.cpr, self.home_theta1,
                self.kin, self.xyz_est, self.fk_ok, self.ref_x, self.ref_v, self.action,
                self._settings, s.obs_low, s.obs_high, self.theta1, self.theta1_dot,
                self.x_true, self.obs, self.reward, self.terminated, self.truncated,
                self.error, self.error_estimated, self.reward_terms, self._scratch,
                self._resetting, self._reset_ok, self._kinds, self._specs, d.check_grid,
                u.lim, u.kin, d.margin, d.sign, self._check_x, self._check_v, plant._key,
                plant._key_time, self._first_grid, self.filled, plant.index.platform_qpos,
                self.start, self.max_steps, self.ended, self.time_s, self.x_ref_now)
        self._steps(self._threads, self.chunksize, *plant.kernel_args(self.substeps, act),
                    *self._tail)

    def _allocate(self, rows: int) -> None:
        x, v = np.zeros((self.n, rows, 3)), np.zeros((self.n, rows, 3))
        if hasattr(self, "ref_x"):
            m = self.ref_x.shape[1]
            x[:, :m], v[:, :m] = self.ref_x, self.ref_v
        self.ref_x, self.ref_v = x, v
        self._tail = None  # _compiled's arguments hold the tables

    def _sample(self, r: int, rows: int) -> None:
        # the reference of robot r at the next `rows` step times (the table grows when an
        # episode is stepped beyond its duration)
        start = int(self.filled[r])
        stop = start + rows
        if stop > self.ref_x.shape[1]:
            self._allocate(max(stop, 2 * self.ref_x.shape[1]))
        if stop <= len(self.step_grid):
            grid = self.step_grid[start:stop]
        else:
            grid = make_grid(np.arange(start, stop) * self.settings.control_period,
                             self.settings.duration)
        self.references[r].fill(grid, self.ref_x[r, start:stop], self.ref_v[r, start:stop])
        self.filled[r] = stop

    def _fallback(self, robots) -> None:
        # PlatformEstimator.update after a failed Newton: the batch forward geometry from the
        # last estimate; when it fails too the last estimate stands
        s = self.settings
        for r in robots:
            fk = kinematics.forward(s.params, self.theta1[r], self.xyz_est[r], max_iter=20)
            if bool(fk.converged):
                self.xyz_est[r] = fk.xyz
            x_ref = self.ref_x[r, self.k[r]]
            self.obs[r, 6:9] = np.clip(self.xyz_est[r], s.obs_low[6:9], s.obs_high[6:9])
            self.error_estimated[r] = float(np.linalg.norm(self.xyz_est[r] - x_ref))
            self.fk_ok[r] = True

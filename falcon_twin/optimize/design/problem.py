"""The designer's multi-objective problem, its Pareto front (pymoo's NSGA-II) and the pick.

Objectives (all per design over the covered poses of the cloud; see
:mod:`~falcon_twin.optimize.design.evaluate`), minimised by NSGA-II as
``(-coverage, -force_min, reach)``; the others are computed for every design and reported:

=================  ===========================================================================
field              meaning
=================  ===========================================================================
coverage           fraction of the cloud covered (joint ranges, working mode, det margin)
force_min_N        force the motors render in every direction after gravity compensation
                   (eq 21, 42), at the worst covered pose; ``force_median_N`` its median
torque_needed_Nm   joint torque that ``f_target`` in every direction at every covered pose needs
step_mm            largest platform step per encoder count at the worst covered pose
inv_cond_mean/min  dexterity, mean and worst ``1/cond(J)``
reach_mm           ``a + b + 2d``; ``a_plus_b_mm``; ``footprint_mm``: diameter of the disc
                   that holds the motors and the cranks at any angle,
                   ``2 (hypot(r, pv0) + a)`` (eq 8)
moving_mass_kg     ``3 (m_a + m_b) + m_c`` (+ the probe when carried)
hazard_det_min     smallest ``mode * det A_r`` over within-range samples of the covered region
                   (negative: the stops admit the other assembly mode there)
=================  ===========================================================================

Constraint (NSGA-II): ``hazard_det_min >= hazard_margin``. The front is the non-dominated set
of every feasible design evaluated (the whole archive, not only the last population).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.stats import qmc
from tqdm import tqdm

from falcon_twin.optimize.design.evaluate import METRICS, evaluate_packed, pack
from falcon_twin.optimize.design.space import DesignSpace
from falcon_twin.params import FalconParams

__all__ = ["Settings", "Designer", "DesignTable", "FrontResult", "pack_params", "run_nsga2",
           "pick_knee", "knee_order", "goal_objectives", "torque_verdict", "GOAL"]

_MM = 1e-3
#: the issue's goal: coverage, force in every direction at every covered pose, a + b
GOAL = {"coverage": 0.99, "force_N": 4.0, "a_plus_b_mm": 300.0}


@dataclass(frozen=True)
class Settings:
    """Evaluation settings (SI). ``tau_max`` None: the base's drive, ``max_joint_torque``."""

    det_margin: float = 0.05
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    tau_max: float | None = None
    f_target: float = GOAL["force_N"]
    hazard_margin: float = 0.0  # dimensionless, on mode * det A_r (rows are unit vectors)
    region_margin: float = 0.025  # m, the covered region: the cloud's box widened by this
    hazard_samples: int = 4096


def pack_params(params: FalconParams, z: float | None = None, *, probe: bool = True) -> np.ndarray:
    """One robot as a packed row, with its own joint ranges and masses; ``z`` default
    ``params.mount_z``."""
    z = params.mount_z if z is None else z
    cols = {k: np.array([getattr(params, k)]) for k in ("a", "b", "d", "r", "pv0", "c", "s")}
    cols["z"] = np.array([z])
    cols["phi"] = np.zeros(1)
    ranges = {"theta1": np.array([params.theta1_range]),
              "theta2_rel": np.array([params.theta2_rel_range]),
              "theta3": np.array([params.theta3_range])}
    masses = {"m_a": np.array([params.m_a]), "m_b": np.array([params.m_b]),
              "m_c": np.array([params.m_c]),
              "payload": np.array([params.probe_mass if probe else 0.0])}
    return pack(cols, ranges, masses, params.phi)[0]


class DesignTable(dict):
    """Columns ``(n,)`` of evaluated designs: decision variables in SI under their names and
    the reported fields (see the module docstring)."""

    def __len__(self) -> int:
        return len(next(iter(self.values()))) if dict.__len__(self) else 0

    def row(self, i: int) -> dict:
        return {k: v[i].item() if hasattr(v[i], "item") else v[i] for k, v in self.items()}

    def take(self, idx) -> DesignTable:
        return DesignTable({k: v[idx] for k, v in self.items()})

    @staticmethod
    def concat(tables: list[DesignTable]) -> DesignTable:
        return DesignTable({k: np.concatenate([t[k] for t in tables]) for k in tables[0]})


def _evaluate_chunk(cloud_xyz, hazard_xyz, P, settings, tau_max, one_thread):
    # Top level so that Dask ships it by reference; a Dask worker runs one numba thread.
    if one_thread:
        numba.set_num_threads(1)
    return evaluate_packed(cloud_xyz, hazard_xyz, P, det_margin=settings.det_margin,
                           gravity=settings.gravity, tau_max=tau_max,
                           f_target=settings.f_target)


def hazard_points(cloud_xyz, n: int, margin: float, seed: int = 0) -> np.ndarray:
    """Quasi-random samples (scrambled Sobol) of the cloud's box widened by ``margin`` (m),
    ``(n, 3)`` in the cloud's frame (each design adds its ``z``)."""
    lo = np.min(cloud_xyz, axis=0) - margin
    hi = np.max(cloud_xyz, axis=0) + margin
    u = qmc.Sobol(3, scramble=True, seed=seed).random(max(int(n), 1))
    return lo + u * (hi - lo)


class Designer:
    """Evaluates decision vectors of a :class:`DesignSpace` on a cloud ``(N, 3)`` (base frame,
    metres; ``orientations`` ``(N, 3, 3)`` optional, kept for a later objective), locally
    (numba threads over designs) or on a Dask ``client`` (chunks of ``chunk`` designs, one
    numba thread per worker task)."""

    def __init__(self, space: DesignSpace, cloud_xyz, settings: Settings | None = None, *,
                 client=None, chunk: int = 50, seed: int = 0, orientations=None) -> None:
        self.space = space
        self.cloud = np.ascontiguousarray(np.asarray(cloud_xyz, dtype=float))
        if self.cloud.ndim != 2 or self.cloud.shape[1] != 3 or len(self.cloud) == 0:
            raise ValueError(f"cloud_xyz must have shape (N, 3), got {self.cloud.shape}")
        # the probe orientations (N, 3, 3) in the same frame, kept for a probe-axis objective
        # (the probe turns in a passive joint); no objective uses them yet
        self.orientations = None if orientations is None else np.asarray(orientations, float)
        if self.orientations is not None and self.orientations.shape != (len(self.cloud), 3, 3):
            raise ValueError(f"orientations must have shape ({len(self.cloud)}, 3, 3), got "
                             f"{self.orientations.shape}")
        self.settings = settings or Settings()
        self.tau_max = (space.base.max_joint_torque if self.settings.tau_max is None
                        else float(self.settings.tau_max))
        if not self.tau_max > 0:
            raise ValueError(f"tau_max must be positive, got {self.tau_max!r} N m")
        self.hazard = hazard_points(self.cloud, self.settings.hazard_samples,
                                    self.settings.region_margin, seed)
        self.client = client
        self.chunk = int(chunk)
        self._cloud_f = self._hazard_f = None
        self.n_evaluated = 0
        self.seconds = 0.0

    # -- evaluation -----------------------------------------------------------------------
    def packed(self, X) -> np.ndarray:
        s = self.space
        return pack(s.columns(X), s.joint_ranges(X), s.masses(X), s.base.phi)

    def raw(self, P: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        if self.client is None:
            out = _evaluate_chunk(self.cloud, self.hazard, P, self.settings, self.tau_max, False)
        else:
            if self._cloud_f is None:
                self._cloud_f = self.client.scatter(self.cloud, broadcast=True)
                self._hazard_f = self.client.scatter(self.hazard, broadcast=True)
            starts = range(0, len(P), self.chunk)
            futs = [self.client.submit(_evaluate_chunk, self._cloud_f, self._hazard_f,
                                       P[s:s + self.chunk], self.settings, self.tau_max, True,
                                       pure=False) for s in starts]
            out = (np.concatenate(self.client.gather(futs)) if futs
                   else np.zeros((0, len(METRICS))))
        self.seconds += time.perf_counter() - t0
        self.n_evaluated += len(P)
        return out

    def evaluate(self, X) -> DesignTable:
        """All fields of the designs ``X`` ``(n, n_var)`` (SI decision vectors)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        return self.table(X, self.packed(X))

    def table(self, X, P, out=None) -> DesignTable:
        out = self.raw(P) if out is None else out
        s = self.space
        col = s.columns(X)
        m = s.masses(X)
        t = DesignTable({n: X[:, i].copy() for i, n in enumerate(s.names)})
        res = {k: out[:, i] for i, k in enumerate(METRICS)}
        n_pts = len(self.cloud)
        t["coverage"] = res["good"] / n_pts
        t["within_fraction"] = res["within"] / n_pts
        t["force_min_N"] = res["force_min"]
        t["force_median_N"] = res["force_median"]
        t["torque_needed_Nm"] = res["torque_needed"]
        cpr = s.base.counts_per_radian
        t["step_mm"] = res["step_max"] / cpr / _MM
        t["inv_cond_mean"] = res["inv_cond_mean"]
        t["inv_cond_min"] = res["inv_cond_min"]
        t["det_min"] = res["det_min"]
        t["hazard_det_min"] = res["hazard_det_min"]
        t["hazard_count"] = res["hazard_count"]
        t["mode"] = res["mode"]
        t["reach_mm"] = (col["a"] + col["b"] + 2 * col["d"]) / _MM
        t["a_plus_b_mm"] = (col["a"] + col["b"]) / _MM
        t["footprint_mm"] = 2 * (np.hypot(col["r"], col["pv0"]) + col["a"]) / _MM
        t["moving_mass_kg"] = 3 * (m["m_a"] + m["m_b"]) + m["m_c"] + m["payload"]
        t["feasible"] = (res["hazard_det_min"] >= self.settings.hazard_margin) & (res["good"] > 0)
        return t

    def evaluate_params(self, params: FalconParams, z: float | None = None) -> dict:
        """The fields of an existing robot (its own joint ranges and masses)."""
        P = pack_params(params, z, probe=self.space.rules.probe)[None, :]
        x = self.space.vector(params, z)[None, :]
        row = self.table(x, P).row(0)
        m = 3 * (params.m_a + params.m_b) + params.m_c + (
            params.probe_mass if self.space.rules.probe else 0.0)
        row["moving_mass_kg"] = m
        return row

    def objectives(self, t: DesignTable) -> tuple[np.ndarray, np.ndarray]:
        """NSGA-II's ``F`` ``(n, 3)`` and ``G`` ``(n, 1)`` (G <= 0 feasible)."""
        force = np.where(np.isfinite(t["force_min_N"]), t["force_min_N"], -100.0)
        F = np.stack([-t["coverage"], -force, t["reach_mm"]], axis=1)
        h = np.where(np.isfinite(t["hazard_det_min"]), t["hazard_det_min"], 0.0)
        G = (self.settings.hazard_margin - h)[:, None]
        G = np.where((t["coverage"] > 0)[:, None], G, np.maximum(G, 1.0))
        return F, G


# -- the front -------------------------------------------------------------------------------
@dataclass
class FrontResult:
    """The archive of every evaluated design, the front's indices into it (sorted by
    coverage, descending), and run figures."""

    archive: DesignTable
    front: np.ndarray
    names: tuple[str, ...]
    seconds: float
    n_evaluated: int
    extra: dict = field(default_factory=dict)

    @property
    def table(self) -> DesignTable:
        return self.archive.take(self.front)

    def x(self, i: int) -> np.ndarray:
        """Decision vector of front design ``i``."""
        return np.array([self.archive[n][self.front[i]] for n in self.names])


def non_dominated(F: np.ndarray) -> np.ndarray:
    """Indices of the non-dominated rows of ``F`` (minimisation), via pymoo."""
    # deferred: pymoo is heavy, only the NSGA-II search needs it
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    if len(F) == 0:
        return np.zeros(0, dtype=int)
    return np.asarray(NonDominatedSorting().do(F, only_non_dominated_front=True), dtype=int)


def goal_objectives(designer: Designer, t: DesignTable, goal: dict | None = None):
    """The goal-focused problem: ``F = (-force_min, reach)``, constraints hazard, coverage
    ``>= goal`` and ``a + b <= goal`` (``G <= 0`` feasible)."""
    goal = goal or GOAL
    F3, G3 = designer.objectives(t)
    F = F3[:, 1:]
    G = np.stack([G3[:, 0], goal["coverage"] - t["coverage"],
                  (t["a_plus_b_mm"] - goal["a_plus_b_mm"]) / 1000.0], axis=1)
    return F, G


def run_nsga2(designer: Designer, *, n_designs: int = 20000, pop_size: int = 200,
              seed: int = 0, initial: list | None = None, progress: bool = False,
              focus: int = 0, goal: dict | None = None) -> FrontResult:
    """NSGA-II (pymoo) over the design space for ``n_designs`` evaluations; ``initial``:
    decision vectors placed in the first population (e.g. the thesis's presets).

    ``focus > 0``: then a second NSGA-II run of ``focus`` designs on the goal-focused problem
    (:func:`goal_objectives`: the goal's coverage and ``a + b`` as constraints, force and
    reach as objectives), started from the first run's designs that are closest to it. The
    front is the non-dominated set of both archives under the three objectives."""
    if n_designs < pop_size:
        raise ValueError(f"n_designs ({n_designs}) must be at least pop_size ({pop_size})")
    space = designer.space
    bar = None
    if progress:
        bar = tqdm(total=n_designs + max(0, focus), unit="design", desc="NSGA-II")
    t0 = time.perf_counter()
    if initial:
        rng = np.random.default_rng(seed)
        x0 = np.clip(np.array(initial, dtype=float), space.lower, space.upper)
        rest = space.lower + rng.random((pop_size - len(x0), len(space.names))) * (
            space.upper - space.lower)
        sampling = np.vstack([x0, rest])
    else:
        sampling = None
    tables = _minimize(designer, designer.objectives, 3, 1, sampling, pop_size, n_designs, seed,
                       bar)
    n_main = sum(len(t) for t in tables)
    extra = {"main_designs": n_main, "focus_designs": 0}
    if focus > 0:
        first = DesignTable.concat(tables)
        F, G = goal_objectives(designer, first, goal)
        violation = np.maximum(G, 0).sum(1)
        order = np.lexsort((F[:, 0], violation))[:pop_size]
        start = np.stack([first[n][order] for n in space.names], axis=1)
        ft = _minimize(designer, lambda t: goal_objectives(designer, t, goal), 2, 3, start,
                       pop_size, focus, seed + 1, bar)
        extra["focus_designs"] = sum(len(t) for t in ft)
        tables += ft
    seconds = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    archive = DesignTable.concat(tables)
    F, G = designer.objectives(archive)
    ok = np.flatnonzero(G[:, 0] <= 0)
    front = ok[non_dominated(F[ok])] if ok.size else np.zeros(0, dtype=int)
    front = front[np.argsort(-archive["coverage"][front], kind="stable")]
    return FrontResult(archive, front, space.names, seconds, len(archive), extra)


def _minimize(designer, objectives, n_obj, n_constr, sampling, pop_size, n_designs, seed, bar):
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.problem import Problem  # deferred: pymoo (heavy)
    from pymoo.operators.sampling.lhs import LHS
    from pymoo.optimize import minimize

    space = designer.space
    tables: list[DesignTable] = []

    class _P(Problem):
        def __init__(self):
            super().__init__(n_var=len(space.names), n_obj=n_obj, n_ieq_constr=n_constr,
                             xl=space.lower, xu=space.upper)

        def _evaluate(self, X, out, *args, **kwargs):
            t = designer.table(X, designer.packed(X))
            tables.append(t)
            out["F"], out["G"] = objectives(t)
            if bar is not None:
                bar.update(len(X))

    algo = NSGA2(pop_size=pop_size, sampling=LHS() if sampling is None else sampling,
                 eliminate_duplicates=True)
    minimize(_P(), algo, ("n_eval", int(n_designs)), seed=seed, verbose=False)
    return tables


def knee_order(front: DesignTable, *, coverage_min: float = GOAL["coverage"],
               goal: dict | None = None) -> tuple[np.ndarray, str]:
    """Indices into ``front`` of the pick's candidates, best first, and the rule.

    Candidates: the front's designs that meet the goal (coverage, force, a + b); if none,
    those with ``coverage >= coverage_min``; if none, the whole front. They are ranked by the
    knee rule: the objectives scaled to [0, 1] over the candidates, distance to the ideal
    point (the best of each), nearest first. The objectives are ``(force_min, reach)`` when
    the candidates cover the goal's share (coverage is then a constraint met, not traded),
    ``(coverage, force_min, reach)`` for the whole front."""
    goal = goal or GOAL
    n = len(front)
    if n == 0:
        raise RuntimeError("the front is empty: no feasible design was found")
    meets = ((front["coverage"] >= goal["coverage"]) & (front["force_min_N"] >= goal["force_N"])
             & (front["a_plus_b_mm"] <= goal["a_plus_b_mm"]))
    if meets.any():
        cand, rule = np.flatnonzero(meets), "knee among the designs that meet the goal"
    elif (front["coverage"] >= coverage_min).any():
        cand = np.flatnonzero(front["coverage"] >= coverage_min)
        rule = f"knee among the designs covering >= {coverage_min:.0%} (none meets the goal)"
    else:
        cand, rule = np.arange(n), "knee of the whole front (none covers enough)"
    F = np.stack([-front["coverage"][cand], -front["force_min_N"][cand],
                  front["reach_mm"][cand]], axis=1)
    if front["coverage"][cand].min() >= min(coverage_min, goal["coverage"]):
        F = F[:, 1:]
    span = F.max(0) - F.min(0)
    Fn = (F - F.min(0)) / np.where(span > 0, span, 1.0)
    return cand[np.argsort(np.linalg.norm(Fn, axis=1), kind="stable")], rule


def pick_knee(front: DesignTable, *, coverage_min: float = GOAL["coverage"],
              goal: dict | None = None) -> tuple[int, str]:
    """The first of :func:`knee_order`: ``(index into front, rule)``."""
    order, rule = knee_order(front, coverage_min=coverage_min, goal=goal)
    return int(order[0]), rule


def torque_verdict(front: DesignTable, goal: dict | None = None) -> dict:
    """Whether the front meets the goal, and otherwise the smallest joint torque (at
    ``Settings.f_target``) among its designs with the goal's coverage and a + b."""
    goal = goal or GOAL
    ok_geo = (front["coverage"] >= goal["coverage"]) & (front["a_plus_b_mm"] <= goal["a_plus_b_mm"])
    meets = ok_geo & (front["force_min_N"] >= goal["force_N"])
    out = {"goal": dict(goal), "met": bool(meets.any()), "n_meeting": int(meets.sum()),
           "n_geometric": int(ok_geo.sum())}
    if ok_geo.any():
        i = int(np.flatnonzero(ok_geo)[np.argmin(front["torque_needed_Nm"][ok_geo])])
        out["least_torque_index"] = i
        out["least_torque_Nm"] = float(front["torque_needed_Nm"][i])
        out["best_force_N"] = float(np.max(front["force_min_N"][ok_geo]))
    return out


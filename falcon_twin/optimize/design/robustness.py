"""How a chosen design holds up off its own cloud: other synthetic seeds, leave-one-patient-out,
and a misplaced robot.

* seeds: the SYNTHETIC cloud regenerated with other seeds, each in its own base frame
  (section 4.2), the design at its ``z``;
* leave-one-patient-out: the base frame computed from all patients but one, the held-out
  patient's poses evaluated in it (a new patient, the robot placed by the others' average);
* placement: the cloud moved by every combination of ``-d, 0, +d`` along x, y and z
  (26 misplacements, ``d = 20 mm`` by default).

A design whose coverage falls below ``collapse`` (a fraction, default 0.95) in any case is
flagged; :func:`robust_pick` uses the same cases to choose among the front's candidates.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np

from falcon_twin.data import base_frame, synthetic_cloud, to_base_frame
from falcon_twin.data.cloud import PoseCloud
from falcon_twin.optimize.design.problem import Designer, DesignTable, Settings
from falcon_twin.optimize.design.space import DesignSpace
from falcon_twin.params import FalconParams

__all__ = ["robustness", "case_clouds", "case_coverage", "robust_pick", "DEFAULT_SEEDS"]

DEFAULT_SEEDS = (1, 2, 3, 4, 5)
_KEYS = ("coverage", "force_min_N", "force_median_N", "step_mm", "inv_cond_min",
         "hazard_det_min")


def _eval(space, settings, params, xyz) -> dict:
    row = Designer(space, xyz, settings).evaluate_params(params)
    return {k: row[k] for k in _KEYS}


def _subset(cloud: PoseCloud, mask) -> PoseCloud:
    return PoseCloud(cloud.time[mask], cloud.position[mask], cloud.quaternion[mask],
                     cloud.patient[mask], cloud.synthetic, cloud.description)


def robustness(space: DesignSpace, settings: Settings, params: FalconParams, *,
               cloud: PoseCloud | None = None, seeds=DEFAULT_SEEDS, placement: float = 0.020,
               collapse: float = 0.95) -> dict:
    """Figures of ``params`` (at its ``mount_z``) in every case; see the module docstring."""
    groups = {"seed": "seeds", "patient": "leave_one_patient_out", "moved": "placement"}
    out: dict = {"collapse_threshold": collapse, **{g: [] for g in groups.values()}}
    for label, xyz in case_clouds(cloud, seeds, placement):
        row = Designer(space, xyz, settings).evaluate_params(params)
        out[groups[label.split()[0]]].append({"case": label, "poses": len(xyz),
                                              **{k: row[k] for k in _KEYS}})
    cases = out["seeds"] + out["leave_one_patient_out"] + out["placement"]
    worst = min(cases, key=lambda c: c["coverage"])
    out["worst_coverage"] = worst["coverage"]
    out["worst_case"] = worst["case"]
    forces = [c["force_min_N"] for c in cases if np.isfinite(c["force_min_N"])]
    out["worst_force_min_N"] = min(forces) if forces else float("nan")
    out["flagged"] = bool(worst["coverage"] < collapse)
    out["summary"] = {
        name: {"coverage_min": min(c["coverage"] for c in out[name]),
               "coverage_median": float(np.median([c["coverage"] for c in out[name]])),
               "force_min_N": min((c["force_min_N"] for c in out[name]
                                   if np.isfinite(c["force_min_N"])), default=float("nan"))}
        for name in groups.values()}
    return out


def _shifts(placement: float) -> list[tuple[float, float, float]]:
    return [s for s in itertools.product((-placement, 0.0, placement), repeat=3) if any(s)]


def case_clouds(cloud: PoseCloud | None = None, seeds=DEFAULT_SEEDS,
                placement: float = 0.020) -> list[tuple[str, np.ndarray]]:
    """Every robustness case as ``(label, cloud (N, 3) in the robot's base frame)``."""
    cloud = synthetic_cloud() if cloud is None else cloud
    cases = []
    for s in seeds:
        xyz, _ = to_base_frame(synthetic_cloud(seed=int(s)))
        cases.append((f"seed {int(s)}", xyz))
    for pid in cloud.patients:
        held = cloud.patient == pid
        xyz, _ = to_base_frame(_subset(cloud, held), base_frame(_subset(cloud, ~held)))
        cases.append((f"patient {int(pid)} left out", xyz))
    xyz0, _ = to_base_frame(cloud)
    for shift in _shifts(placement):
        cases.append(("moved " + ", ".join(f"{v * 1e3:+.0f}" for v in shift) + " mm",
                      xyz0 + np.array(shift)))
    return cases


def case_coverage(designer: Designer, X, cases) -> np.ndarray:
    """Coverage ``(n, n_cases)`` of the designs ``X`` in every case of :func:`case_clouds`."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    settings = replace(designer.settings, hazard_samples=1)
    out = []
    for _, xyz in cases:
        d = Designer(designer.space, xyz, settings)
        out.append(d.table(X, d.packed(X))["coverage"])
    return np.stack(out, axis=1)


def robust_pick(designer: Designer, front: DesignTable, candidates, *, collapse: float = 0.95,
                cases=None, max_candidates: int = 600):
    """Among ``candidates`` (indices into ``front``, best first by the knee rule), the first
    whose coverage stays at or above ``collapse`` in every robustness case; returns
    ``(index, worst coverage, number of candidates that hold)``. When none holds, the
    candidate with the best worst case (it is then flagged)."""
    cases = case_clouds() if cases is None else cases
    cand = np.asarray(candidates)[:max_candidates]
    X = np.stack([front[n][cand] for n in designer.space.names], axis=1)
    worst = case_coverage(designer, X, cases).min(axis=1)
    holds = np.flatnonzero(worst >= collapse)
    if holds.size:
        return int(cand[holds[0]]), float(worst[holds[0]]), int(holds.size)
    j = int(np.argmax(worst))
    return int(cand[j]), float(worst[j]), 0

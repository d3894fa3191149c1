"""How a chosen design holds up off its own cloud: other synthetic seeds, leave-one-patient-out,
and a misplaced robot.

* seeds: the SYNTHETIC cloud regenerated with other seeds, each in its own base frame
  (section 4.2), the design at its ``z``;
* leave-one-patient-out: the base frame computed from all patients but one, the held-out
  patient's poses evaluated in it (a new patient, the robot placed by the others' average);
* placement: the cloud moved by every combination of ``-d, 0, +d`` along x, y and z
  (26 misplacements, ``d = 20 mm`` by default).

A design whose coverage falls below ``collapse`` (a fraction, default 0.95) in any case is
flagged.
"""

from __future__ import annotations

import itertools

import numpy as np

from falcon_twin.data import base_frame, synthetic_cloud, to_base_frame
from falcon_twin.data.cloud import PoseCloud
from falcon_twin.optimize.design.problem import Designer, DesignTable, Settings
from falcon_twin.optimize.design.space import DesignSpace
from falcon_twin.params import FalconParams

__all__ = ["robustness", "placement_coverage", "robust_pick", "DEFAULT_SEEDS"]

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
    cloud = synthetic_cloud() if cloud is None else cloud
    out: dict = {"collapse_threshold": collapse, "seeds": [], "leave_one_patient_out": [],
                 "placement": []}
    for s in seeds:
        xyz, _ = to_base_frame(synthetic_cloud(seed=int(s)))
        out["seeds"].append({"seed": int(s), **_eval(space, settings, params, xyz)})
    for pid in cloud.patients:
        held = cloud.patient == pid
        frame = base_frame(_subset(cloud, ~held))
        xyz, _ = to_base_frame(_subset(cloud, held), frame)
        out["leave_one_patient_out"].append({"patient": int(pid), "poses": int(held.sum()),
                                             **_eval(space, settings, params, xyz)})
    xyz0, _ = to_base_frame(cloud)
    for shift in itertools.product((-placement, 0.0, placement), repeat=3):
        if not any(shift):
            continue
        row = _eval(space, settings, params, xyz0 + np.array(shift))
        out["placement"].append({"shift_mm": [v * 1e3 for v in shift], **row})
    cases = out["seeds"] + out["leave_one_patient_out"] + out["placement"]
    worst = min(cases, key=lambda c: c["coverage"])
    out["worst_coverage"] = worst["coverage"]
    out["worst_case"] = {k: v for k, v in worst.items() if k not in _KEYS}
    forces = [c["force_min_N"] for c in cases if np.isfinite(c["force_min_N"])]
    out["worst_force_min_N"] = min(forces) if forces else float("nan")
    out["flagged"] = bool(worst["coverage"] < collapse)
    out["summary"] = {
        name: {"coverage_min": min(c["coverage"] for c in out[name]),
               "coverage_median": float(np.median([c["coverage"] for c in out[name]])),
               "force_min_N": min((c["force_min_N"] for c in out[name]
                                   if np.isfinite(c["force_min_N"])), default=float("nan"))}
        for name in ("seeds", "leave_one_patient_out", "placement")}
    return out


def _shifts(placement: float) -> list[tuple[float, float, float]]:
    return [s for s in itertools.product((-placement, 0.0, placement), repeat=3) if any(s)]


def placement_coverage(designer: Designer, X, placement: float = 0.020) -> np.ndarray:
    """Coverage ``(n, 26)`` of the designs ``X`` with the cloud moved by each misplacement."""
    from dataclasses import replace

    X = np.atleast_2d(np.asarray(X, dtype=float))
    settings = replace(designer.settings, hazard_samples=1)
    out = []
    for shift in _shifts(placement):
        d = Designer(designer.space, designer.cloud + np.array(shift), settings)
        out.append(d.table(X, d.packed(X))["coverage"])
    return np.stack(out, axis=1)


def robust_pick(designer: Designer, front: DesignTable, order, *, placement: float = 0.020,
                collapse: float = 0.95, batch: int = 16, max_tried: int = 128):
    """The first design of ``order`` (indices into ``front``, best first) whose coverage stays
    at or above ``collapse`` under every misplacement of ``placement``; returns
    ``(index, worst coverage, tried)``, or the first of ``order`` when none does within
    ``max_tried`` (its worst coverage tells that it is flagged)."""
    names = designer.space.names
    first = None
    order = np.asarray(order)[:max_tried]
    for s in range(0, len(order), batch):
        idx = order[s:s + batch]
        X = np.stack([front[n][idx] for n in names], axis=1)
        worst = placement_coverage(designer, X, placement).min(axis=1)
        if first is None:
            first = (int(idx[0]), float(worst[0]))
        ok = np.flatnonzero(worst >= collapse)
        if ok.size:
            return int(idx[ok[0]]), float(worst[ok[0]]), s + int(ok[0]) + 1
    return first[0], first[1], len(order)

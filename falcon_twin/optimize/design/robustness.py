"""How a chosen design holds up off its own cloud: other clouds of the same kind,
leave-one-patient-out, and a misplaced robot.

* seeds (a SYNTHETIC cloud): the synthetic cloud regenerated with other seeds (as many poses and
  patients as the cloud), each in its own base frame (section 4.2), the design at its ``z``;
* bootstrap (a tracked cloud, the user's: other seeds mean nothing for it): as many clouds as
  there are seeds, each of the cloud's patients drawn with replacement (seeded), each in its own
  base frame: the robot placed by another sample of the same patients. A cloud of one patient
  cannot be resampled: the cases are skipped and a note says so;
* leave-one-patient-out: the base frame computed from all patients but one, the held-out
  patient's poses evaluated in it (a new patient, the robot placed by the others' average);
  with one patient it cannot be done: skipped, with a note (no patients are invented);
* placement: the cloud moved by every combination of ``-d, 0, +d`` along x, y and z
  (26 misplacements, ``d = 20 mm`` by default).

Every case is built from the cloud given (None: the SYNTHETIC cloud). A design whose coverage
falls below ``collapse`` (a fraction, default 0.95) in any case is flagged; :func:`robust_order`
uses the same cases to rank the front's candidates for the pick.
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

__all__ = ["robustness", "case_clouds", "case_coverage", "robust_order", "DEFAULT_SEEDS",
           "GROUPS"]

DEFAULT_SEEDS = (1, 2, 3, 4, 5)
#: the case groups: the first word of a case's label, and its key in :func:`robustness`
GROUPS = {"seed": "seeds", "bootstrap": "bootstrap", "patient": "leave_one_patient_out",
          "moved": "placement"}
_KEYS = ("coverage", "force_min_N", "force_median_N", "step_mm", "inv_cond_min",
         "hazard_det_min")


def _subset(cloud: PoseCloud, mask) -> PoseCloud:
    return PoseCloud(cloud.time[mask], cloud.position[mask], cloud.quaternion[mask],
                     cloud.patient[mask], cloud.synthetic, cloud.description)


def _resample(cloud: PoseCloud, chosen) -> PoseCloud:
    # the chosen patients' poses (repeats allowed), renumbered 0..k-1 so repeats stay apart
    idx = [np.flatnonzero(cloud.patient == pid) for pid in chosen]
    sel = np.concatenate(idx)
    pat = np.concatenate([np.full(len(i), k) for k, i in enumerate(idx)])
    return PoseCloud(cloud.time[sel], cloud.position[sel], cloud.quaternion[sel], pat,
                     cloud.synthetic, cloud.description)


def robustness(space: DesignSpace, settings: Settings, params: FalconParams, *,
               cloud: PoseCloud | None = None, seeds=DEFAULT_SEEDS, placement: float = 0.020,
               collapse: float = 0.95) -> dict:
    """Figures of ``params`` (at its ``mount_z``) in every case of ``cloud`` (None: the
    SYNTHETIC cloud); see the module docstring. Keys: one list of cases per group of
    :data:`GROUPS` (empty when skipped), ``notes`` (why a group was skipped), ``worst_coverage``,
    ``worst_case``, ``worst_force_min_N``, ``flagged`` (worst coverage below ``collapse``),
    ``summary`` per group (None when skipped)."""
    cases, notes = case_clouds(cloud, seeds, placement)
    out: dict = {"collapse_threshold": collapse, **{g: [] for g in GROUPS.values()},
                 "notes": notes}
    for label, xyz in cases:
        row = Designer(space, xyz, settings).evaluate_params(params)
        out[GROUPS[label.split()[0]]].append({"case": label, "poses": len(xyz),
                                              **{k: row[k] for k in _KEYS}})
    every = [c for g in GROUPS.values() for c in out[g]]
    worst = min(every, key=lambda c: c["coverage"])
    out["worst_coverage"] = worst["coverage"]
    out["worst_case"] = worst["case"]
    forces = [c["force_min_N"] for c in every if np.isfinite(c["force_min_N"])]
    out["worst_force_min_N"] = min(forces) if forces else float("nan")
    out["flagged"] = bool(worst["coverage"] < collapse)
    out["summary"] = {
        name: {"coverage_min": min(c["coverage"] for c in out[name]),
               "coverage_median": float(np.median([c["coverage"] for c in out[name]])),
               "force_min_N": min((c["force_min_N"] for c in out[name]
                                   if np.isfinite(c["force_min_N"])), default=float("nan"))}
        if out[name] else None
        for name in GROUPS.values()}
    return out


def _shifts(placement: float) -> list[tuple[float, float, float]]:
    return [s for s in itertools.product((-placement, 0.0, placement), repeat=3) if any(s)]


def case_clouds(cloud: PoseCloud | None = None, seeds=DEFAULT_SEEDS, placement: float = 0.020,
                ) -> tuple[list[tuple[str, np.ndarray]], list[str]]:
    """Every robustness case of ``cloud`` (None: the SYNTHETIC cloud) as ``(label, cloud
    (N, 3) in the robot's base frame)``, and notes on the cases that cannot be made for it
    (see the module docstring)."""
    cloud = synthetic_cloud() if cloud is None else cloud
    cases, notes = [], []
    patients = cloud.patients
    if cloud.synthetic:
        for s in seeds:
            other = synthetic_cloud(seed=int(s), n_poses=len(cloud), n_patients=len(patients))
            cases.append((f"seed {int(s)}", to_base_frame(other)[0]))
    elif len(patients) > 1:
        rng = np.random.default_rng(0)
        for k in range(len(seeds)):
            chosen = rng.choice(patients, size=len(patients), replace=True)
            cases.append((f"bootstrap {k + 1} (patients {', '.join(map(str, chosen))})",
                          to_base_frame(_resample(cloud, chosen))[0]))
        notes.append(f"the cloud is not synthetic: instead of other seeds, {len(seeds)} "
                     "bootstrap clouds of its patients (drawn with replacement)")
    else:
        notes.append("the cloud is not synthetic and has one patient: no other seeds and no "
                     "bootstrap of patients")
    if len(patients) > 1:
        for pid in patients:
            held = cloud.patient == pid
            xyz, _ = to_base_frame(_subset(cloud, held), base_frame(_subset(cloud, ~held)))
            cases.append((f"patient {int(pid)} left out", xyz))
    else:
        notes.append(f"leave-one-patient-out cannot be done: the cloud has one patient "
                     f"({int(patients[0])})")
    xyz0, _ = to_base_frame(cloud)
    for shift in _shifts(placement):
        cases.append(("moved " + ", ".join(f"{v * 1e3:+.0f}" for v in shift) + " mm",
                      xyz0 + np.array(shift)))
    return cases, notes


def case_coverage(designer: Designer, X, cases) -> np.ndarray:
    """Coverage ``(n, n_cases)`` of the designs ``X`` in every case of :func:`case_clouds`."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    settings = replace(designer.settings, hazard_samples=1)
    out = []
    for _, xyz in cases:
        d = Designer(designer.space, xyz, settings)
        out.append(d.table(X, d.packed(X))["coverage"])
    return np.stack(out, axis=1)


def robust_order(designer: Designer, front: DesignTable, candidates, *, cloud=None,
                 collapse: float = 0.95, cases=None, max_candidates: int = 600):
    """The first ``max_candidates`` of ``candidates`` (indices into ``front``, best first by
    the knee rule) reordered for the pick: those whose coverage stays at or above ``collapse``
    in every robustness case of ``cloud`` (``cases``: :func:`case_clouds`' cases, default
    those of ``cloud``; None: the SYNTHETIC cloud) in their knee order, then the others by their
    worst case, best first (a pick among them is flagged). Returns ``(order, worst coverage of
    each, number that hold)``."""
    cases = case_clouds(cloud)[0] if cases is None else cases
    cand = np.asarray(candidates)[:max_candidates]
    X = np.stack([front[n][cand] for n in designer.space.names], axis=1)
    worst = case_coverage(designer, X, cases).min(axis=1)
    holds = worst >= collapse
    rest = np.flatnonzero(~holds)
    rest = rest[np.argsort(-worst[rest], kind="stable")]
    idx = np.concatenate([np.flatnonzero(holds), rest])
    return cand[idx], worst[idx], int(holds.sum())

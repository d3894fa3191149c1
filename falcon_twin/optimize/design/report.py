"""The designer's front and pick as rows and files: the front's rows (variables in mm / deg),
loading a ``front.json``, saving a design as a FalconParams file, the presets' rows, the numpy
cross-check of a design and its one-line description. The whole run and its results folder
(front, pick, maps, Fig 12, robustness, summaries) is
:func:`falcon_twin.experiments.design.run_designer`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from falcon_twin import dynamics, kinematics, workspace
from falcon_twin.optimize.design.problem import (
    GOAL,
    Designer,
    DesignTable,
    pack_params,
)
from falcon_twin.optimize.design.space import _ANGLES, DesignSpace, Rules, parse_space
from falcon_twin.optimize.report import THESIS_OPTIMUM_Z, thesis_optimum
from falcon_twin.params import FalconParams

__all__ = ["front_rows", "load_front", "save_design", "preset_rows", "numpy_check",
           "dense_hazard", "first_hazard_free", "describe", "unit"]

_MM = 1e-3
_DEG = math.pi / 180.0
_THESIS_Z = THESIS_OPTIMUM_Z  # the thesis's z (ERRATA E10: printed 10 mm, meant 100 mm)


def _file_value(name: str, v: float) -> float:
    if name in _ANGLES or name == "knee_max":
        return v / _DEG
    return v / _MM


def unit(name: str) -> str:
    """The unit of a design variable in the files a person reads: ``"deg"`` or ``"mm"``."""
    return "deg" if name in _ANGLES else "mm"


def front_rows(table: DesignTable, names) -> list[dict]:
    """One dict per design: ``index``, variables as ``<name>_mm`` / ``<name>_deg``, fields."""
    rows = []
    for i in range(len(table)):
        r = table.row(i)
        row = {"index": i}
        for n in names:
            row[f"{n}_{unit(n)}"] = _file_value(n, r.pop(n))
        row.update({k: (bool(v) if isinstance(v, bool | np.bool_) else v) for k, v in r.items()})
        rows.append(row)
    return rows


def load_front(path) -> tuple[DesignSpace, list[dict], dict]:
    """The design space, the front's rows and the settings of a ``front.json``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no front file (run falcon-twin design first)")
    try:
        data = json.loads(path.read_text())
        space = parse_space(data["space_toml"], base=FalconParams.from_toml(data["base_toml"]),
                            rules=Rules(**data["rules"]), source=str(path))
        rows, settings = data["front"], data["settings"]
        if not isinstance(rows, list) or not isinstance(settings, dict):
            raise TypeError("'front' must be a list and 'settings' a table")
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not a front file of falcon-twin design (not valid JSON: "
                         f"{exc})") from None
    except KeyError as exc:
        raise ValueError(f"{path}: not a front file of falcon-twin design (no key "
                         f"{exc.args[0]!r})") from None
    except (TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: not a front file of falcon-twin design ({exc})") from None
    return space, rows, settings


def row_vector(space: DesignSpace, row: dict) -> np.ndarray:
    scale = {n: (_DEG if n in _ANGLES else _MM) for n in space.names}
    return np.array([row[f"{n}_{unit(n)}"] * scale[n] for n in space.names])


def save_design(space: DesignSpace, x, path, name: str) -> FalconParams:
    """Design ``x`` as a FalconParams TOML file (its ``mount_z`` is ``z``)."""
    params = space.params(x, name=name)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    params.save(path)
    return params


def preset_rows(designer: Designer, zs=None) -> dict[str, dict]:
    """The thesis's two robots (their own joint ranges and masses) at the thesis's z, the
    thesis's lengths on the original's ranges and masses (as in Algorithm 1), and the
    optimized robot at the z that covers most of this cloud."""
    rows = {}
    for name in ("original", "optimized"):
        p = FalconParams.preset(name)
        rows[f"{name} (z = 100 mm)"] = {**designer.evaluate_params(p, _THESIS_Z), "z_mm": 100.0}
    # the thesis's lengths on the original's joint ranges and masses, as Algorithm 1 used them
    p = thesis_optimum(FalconParams.preset("original"))
    rows["thesis lengths, original ranges (z = 100 mm)"] = {
        **designer.evaluate_params(p, _THESIS_Z), "z_mm": 100.0}
    p = FalconParams.preset("optimized")
    zs = np.arange(0.05, 0.40001, 0.005) if zs is None else np.asarray(zs)
    P = np.stack([pack_params(p, z, probe=designer.space.rules.probe) for z in zs])
    x = np.stack([designer.space.vector(p, z) for z in zs])
    t = designer.table(x, P)
    k = int(np.argmax(t["coverage"]))
    rows[f"optimized (best z = {zs[k] / _MM:.0f} mm)"] = {**designer.evaluate_params(p, zs[k]),
                                                          "z_mm": zs[k] / _MM}
    return rows


def dense_hazard(params: FalconParams, cloud_xyz, region_margin: float, *,
                 dense: int = 1_000_000) -> dict:
    """``dense`` uniform samples (seeded; whole blocks of 250,000) of the covered region (the
    cloud's box at ``params.mount_z`` widened by ``region_margin``, m) checked with
    :mod:`falcon_twin.kinematics` for configurations of the other assembly mode within the
    joint ranges (the designer's constraint, denser than the run's samples). Returns
    ``hazard_dense_samples``, ``hazard_dense_within_ranges``, ``hazard_dense_other_mode``
    (0: the design passes)."""
    x = np.asarray(cloud_xyz) + np.array([0.0, 0.0, params.mount_z])
    sign = float(np.sign(kinematics.det_Ar(params, workspace.home_position(params))))
    rng = np.random.default_rng(0)
    lo = x.min(0) - region_margin
    hi = x.max(0) + region_margin
    n_bad = n_within = 0
    for _ in range(dense // 250_000):
        pts = lo + rng.random((250_000, 3)) * (hi - lo)
        within = kinematics.inverse(params, pts).within_limits
        det = kinematics.det_Ar(params, pts[within])
        n_within += int(within.sum())
        n_bad += int(np.count_nonzero(np.sign(det) != sign))
    return {"hazard_dense_samples": (dense // 250_000) * 250_000,
            "hazard_dense_within_ranges": n_within, "hazard_dense_other_mode": n_bad}


def numpy_check(params: FalconParams, cloud_xyz, designer: Designer, *,
                dense: int = 1_000_000, hazard: dict | None = None) -> dict:
    """The pick's figures recomputed with :mod:`falcon_twin.kinematics` and
    :mod:`falcon_twin.dynamics` (numpy, no kernel), for the record; and :func:`dense_hazard`
    with ``dense`` samples (``hazard``: its result when already computed)."""
    x = np.asarray(cloud_xyz) + np.array([0.0, 0.0, params.mount_z])
    s = designer.settings
    m_extra = params.probe_mass if designer.space.rules.probe else 0.0
    heavy = params.replace(m_c=params.m_c + m_extra)
    sign = float(np.sign(kinematics.det_Ar(params, workspace.home_position(params))))
    good = workspace.usable(params, x, z_min=-np.inf, det_margin=s.det_margin, mode_sign=sign)
    if not good.any():
        return {"coverage": 0.0}
    J = kinematics.jacobian(params, xyz=x[good])
    G = dynamics.gravity(heavy, xyz=x[good], gravity=s.gravity)
    col = np.linalg.norm(J, axis=-2)
    f = ((designer.tau_max - np.abs(G)) / col).min(-1)
    if hazard is None:
        hazard = dense_hazard(params, cloud_xyz, s.region_margin, dense=dense)
    return {"coverage": float(good.mean()), "force_min_N": float(f.min()), **hazard,
            "force_median_N": float(np.median(f)),
            "step_mm": float(col.max() / params.counts_per_radian / _MM),
            "inv_cond_min": float((1.0 / kinematics.condition_number(J)).min())}


def first_hazard_free(space: DesignSpace, front: DesignTable, order, cloud_xyz,
                      region_margin: float, *, dense: int = 1_000_000,
                      max_checks: int = 25) -> tuple[int | None, dict | None, list[dict]]:
    """The pick's dense hazard rule: the first design of ``order`` (indices into ``front``, in
    the pick's order) with no configuration of the other assembly mode within its joint ranges
    in :func:`dense_hazard`'s ``dense`` samples; candidates are checked lazily, at most
    ``max_checks`` of them. Returns ``(index or None, its dense check, the rejected
    candidates: index, reason and counts)``."""
    rejected = []
    for i in np.asarray(order)[:max_checks]:
        i = int(i)
        x = np.array([front[n][i] for n in space.names])
        h = dense_hazard(space.params(x), cloud_xyz, region_margin, dense=dense)
        if h["hazard_dense_other_mode"] == 0:
            return i, h, rejected
        rejected.append({"index": i, "reason": (
            f"{h['hazard_dense_other_mode']} of {h['hazard_dense_within_ranges']} dense samples "
            f"within the joint ranges (of {h['hazard_dense_samples']}) are in the other "
            "assembly mode"), **h})
    return None, None, rejected


def describe(row: dict) -> str:
    """One line of a design's figures."""
    def g(k, spec):
        v = row.get(k)
        return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else \
            format(v, spec)
    return (f"coverage {g('coverage', '.2%')}, force >= {g('force_min_N', '.2f')} N "
            f"(median {g('force_median_N', '.2f')} N), torque for "
            f"{GOAL['force_N']:g} N {g('torque_needed_Nm', '.3f')} N m, step "
            f"{g('step_mm', '.3f')} mm/count, 1/cond mean {g('inv_cond_mean', '.3f')} min "
            f"{g('inv_cond_min', '.3f')}, reach {g('reach_mm', '.0f')} mm, a+b "
            f"{g('a_plus_b_mm', '.0f')} mm, footprint {g('footprint_mm', '.0f')} mm, moving "
            f"mass {g('moving_mass_kg', '.3f')} kg, hazard min det {g('hazard_det_min', '.3f')}")

"""The designer's whole run and its files: front, pick, maps, Fig 12, robustness, summaries.

Files written into ``out`` (all JSON strict: non-finite numbers become null):

==================  =======================================================================
file                content
==================  =======================================================================
front.json          the front's designs (index, variables in mm / deg, every field), the
                    design space, the settings, the presets' rows, the verdict
archive.npz         every evaluated design (decision vectors SI, fields)
front.png           force vs coverage vs size, the thesis's presets and the pick on them
pick.toml           the pick as a FalconParams file (mm, deg; ``mount_z`` is its z)
pick.json           the pick's figures, the numpy cross-check, robustness
maps_pick.png       force, cond(J), det A_r and resolution over the cloud for the pick
fig12_pick.png      thesis Fig 12 (usable workspaces) with the cloud drawn inside each
summary.json        run figures (designs, seconds, designs/s) and the verdict
index.html          one page with the summary, the pick, the presets, robustness, the plots
design_<k>.toml     front design ``k`` (``--index k``)
==================  =======================================================================
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from falcon_twin import dynamics, kinematics, workspace
from falcon_twin.experiments.results import to_jsonable, write_index
from falcon_twin.optimize.design.evaluate import point_maps
from falcon_twin.optimize.design.problem import (
    GOAL,
    Designer,
    DesignTable,
    FrontResult,
    knee_order,
    pack_params,
    run_nsga2,
    torque_verdict,
)
from falcon_twin.optimize.design.robustness import robust_pick, robustness
from falcon_twin.optimize.design.space import _ANGLES, DesignSpace, Rules, parse_space
from falcon_twin.optimize.report import thesis_optimum
from falcon_twin.params import FalconParams

__all__ = ["write_json_strict", "front_rows", "load_front", "save_design", "preset_rows",
           "numpy_check", "run_designer", "describe"]

_MM = 1e-3
_DEG = math.pi / 180.0
_MAX_CANDIDATES = 600  # pick candidates checked for robustness, nearest the knee first
_THESIS_Z = 0.100  # the thesis's z (ERRATA E10: printed 10 mm, meant 100 mm)


def write_json_strict(path, data) -> Path:
    """JSON with non-finite floats as null; raises if anything non-finite slipped through."""
    path = Path(path)
    path.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
    return path


def _file_value(name: str, v: float) -> float:
    if name in _ANGLES or name == "knee_max":
        return v / _DEG
    return v / _MM


def _unit(name: str) -> str:
    return "deg" if name in _ANGLES else "mm"


def front_rows(table: DesignTable, names) -> list[dict]:
    """One dict per design: ``index``, variables as ``<name>_mm`` / ``<name>_deg``, fields."""
    rows = []
    for i in range(len(table)):
        r = table.row(i)
        row = {"index": i}
        for n in names:
            row[f"{n}_{_unit(n)}"] = _file_value(n, r.pop(n))
        row.update({k: (bool(v) if isinstance(v, bool | np.bool_) else v) for k, v in r.items()})
        rows.append(row)
    return rows


def load_front(path) -> tuple[DesignSpace, list[dict], dict]:
    """The design space, the front's rows and the settings of a ``front.json``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no front file (run falcon-twin design first)")
    data = json.loads(path.read_text())
    space = parse_space(data["space_toml"], base=FalconParams.from_toml(data["base_toml"]),
                        rules=Rules(**data["rules"]), source=str(path))
    return space, data["front"], data["settings"]


def row_vector(space: DesignSpace, row: dict) -> np.ndarray:
    scale = {n: (_DEG if n in _ANGLES else _MM) for n in space.names}
    return np.array([row[f"{n}_{_unit(n)}"] * scale[n] for n in space.names])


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


def numpy_check(params: FalconParams, cloud_xyz, designer: Designer, *,
                dense: int = 1_000_000) -> dict:
    """The pick's figures recomputed with :mod:`falcon_twin.kinematics` and
    :mod:`falcon_twin.dynamics` (numpy, no kernel), for the record; and ``dense`` uniform
    samples of the covered region (the cloud's box at ``z`` widened by the region margin)
    checked for configurations of the other assembly mode within the joint ranges."""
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
    # the other mode within the joint ranges: dense uniform samples of the covered region
    rng = np.random.default_rng(0)
    lo = x.min(0) - s.region_margin
    hi = x.max(0) + s.region_margin
    n_bad = n_within = 0
    for _ in range(dense // 250_000):
        pts = lo + rng.random((250_000, 3)) * (hi - lo)
        within = kinematics.inverse(params, pts).within_limits
        det = kinematics.det_Ar(params, pts[within])
        n_within += int(within.sum())
        n_bad += int(np.count_nonzero(np.sign(det) != sign))
    return {"coverage": float(good.mean()), "force_min_N": float(f.min()),
            "hazard_dense_samples": (dense // 250_000) * 250_000,
            "hazard_dense_within_ranges": n_within, "hazard_dense_other_mode": n_bad,
            "force_median_N": float(np.median(f)),
            "step_mm": float(col.max() / params.counts_per_radian / _MM),
            "inv_cond_min": float((1.0 / kinematics.condition_number(J)).min())}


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


def _figures(out: Path, space, designer, params, cloud_xyz, label,
             spacing: float | None = None) -> dict:
    # deferred: the figures need matplotlib (heavy), the tables do not
    from falcon_twin.optimize.design.plots import plot_maps
    from falcon_twin.plots.workspace import plot_workspaces

    P = pack_params(params, probe=space.rules.probe)
    s = designer.settings
    maps = point_maps(cloud_xyz, P, det_margin=s.det_margin, gravity=s.gravity,
                      tau_max=designer.tau_max, f_target=s.f_target)
    files = {"maps": str(plot_maps(cloud_xyz, maps, out / f"maps_{label}.png", label=params.name,
                                   z=params.mount_z,
                                   counts_per_radian=params.counts_per_radian))}
    spaces, clouds = [], []
    for p, z in ((FalconParams.preset("original"), _THESIS_Z),
                 (FalconParams.preset("optimized"), _THESIS_Z), (params, params.mount_z)):
        try:
            ws = workspace.sample(p, spacing=spacing)
        except ValueError as exc:
            files.setdefault("workspace_errors", []).append(f"{p.name}: {exc}")
            continue
        spaces.append(dataclasses.replace(ws, params=p))
        clouds.append(np.asarray(cloud_xyz) + np.array([0.0, 0.0, z]))  # Algorithm 1 line 9
    if spaces:
        files["fig12"] = str(plot_workspaces(spaces, out / f"fig12_{label}.png", clouds=clouds))
    return files


def run_designer(space: DesignSpace, cloud_xyz, designer: Designer, out, *,
                 n_designs: int = 20000, pop_size: int = 200, seed: int = 0,
                 progress: bool = False, robust: bool = True, cloud_label: str = "",
                 focus: int = 10000, collapse: float = 0.95, spacing: float | None = None,
                 log=print) -> dict:
    """NSGA-II, the front and its figure, the pick and its files (see the module docstring)."""
    from falcon_twin.optimize.design.plots import plot_front  # deferred: matplotlib (heavy)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    initial = [space.vector(FalconParams.preset(n), _THESIS_Z) for n in ("original", "optimized")]
    res: FrontResult = run_nsga2(designer, n_designs=n_designs, pop_size=pop_size, seed=seed,
                                 initial=initial, progress=progress, focus=focus)
    rate = res.n_evaluated / res.seconds if res.seconds > 0 else float("nan")
    log(f"NSGA-II: {res.n_evaluated} designs ({res.extra['main_designs']} on the front's "
        f"three objectives, {res.extra['focus_designs']} focused on the goal) in "
        f"{res.seconds:.1f} s ({rate:.0f} designs/s, kernel {designer.seconds:.1f} s), "
        f"{len(res.front)} on the front")
    front = res.table
    presets = preset_rows(designer)
    order, rule = knee_order(front)
    log(f"robustness of the {min(len(order), _MAX_CANDIDATES)} pick candidates (5 seeds, "
        "each patient left out, 26 misplacements)...")
    k, worst_case, n_hold = robust_pick(designer, front, order, collapse=collapse,
                                        max_candidates=_MAX_CANDIDATES)
    if n_hold:
        skipped = int(np.flatnonzero(order == k)[0])
        rule += (f"; of those {n_hold} keep >= {collapse:.0%} coverage on other seeds, with a "
                 f"patient left out and 20 mm misplaced: the pick is the best of them by the "
                 f"knee rule ({skipped} nearer the knee lose it)")
    else:
        rule += (f"; none keeps {collapse:.0%} coverage in every robustness case: the pick is "
                 f"the one with the best worst case ({worst_case:.1%}), FLAGGED")
    verdict = torque_verdict(front)
    np.savez_compressed(out / "archive.npz", **{k2: np.asarray(v) for k2, v in res.archive.items()})
    rows = front_rows(front, space.names)
    s = designer.settings
    settings = {**dataclasses.asdict(s), "tau_max_Nm": designer.tau_max,
                "n_points": len(designer.cloud), "cloud": cloud_label}
    write_json_strict(out / "front.json", {
        "space_toml": space.to_toml(), "base_toml": space.base.to_toml(),
        "rules": dataclasses.asdict(space.rules), "settings": settings, "front": rows,
        "presets": presets, "pick": {"index": k, "rule": rule}, "verdict": verdict})
    params = save_design(space, res.x(k), out / "pick.toml", name="design-pick")
    fig = plot_front(front, out / "front.png", archive=res.archive, presets=presets, pick=k,
                     title=f"Designer's front: {res.n_evaluated} designs, NSGA-II; "
                           f"motors {designer.tau_max:.3f} N m; {cloud_label}")
    pick = {"index": k, "rule": rule, "robust_worst_coverage": worst_case, **rows[k]}
    files = _figures(out, space, designer, params, designer.cloud, "pick", spacing)
    check = numpy_check(params, designer.cloud, designer)
    robust_out = robustness(space, s, params, collapse=collapse) if robust else None
    log(f"front: {fig}")
    log(f"pick (front #{k}, {rule}): " + ", ".join(
        f"{n}={rows[k][f'{n}_{_unit(n)}']:.1f} {_unit(n)}" for n in space.names))
    log("  " + describe(rows[k]))
    log(f"  numpy cross-check: {check}")
    for label, r in presets.items():
        log(f"{label}: " + describe(r))
    if verdict["met"]:
        log(f"GOAL MET by {verdict['n_meeting']} front designs (coverage >= 99 %, >= 4 N in "
            "every direction at every covered pose, a + b <= 300 mm)")
    else:
        extra = (f"; the least joint torque that gives {s.f_target:g} N at every covered pose "
                 f"among the {verdict['n_geometric']} front designs with coverage >= 99 % and "
                 f"a + b <= 300 mm: {verdict.get('least_torque_Nm', float('nan')):.3f} N m "
                 f"(front #{verdict.get('least_torque_index')}; the motors give "
                 f"{designer.tau_max:.3f} N m); best force there "
                 f"{verdict.get('best_force_N', float('nan')):.2f} N"
                 if verdict["n_geometric"] else "; no front design covers 99 % with a + b "
                 "<= 300 mm")
        log("GOAL NOT MET on this front" + extra)
    if robust_out is not None:
        log(f"robustness: worst coverage {robust_out['worst_coverage']:.2%} "
            f"({robust_out['worst_case']}), worst force {robust_out['worst_force_min_N']:.2f} N"
            + ("; FLAGGED: coverage collapses" if robust_out["flagged"] else ""))
    write_json_strict(out / "pick.json", {"pick": pick, "numpy_check": check,
                                          "robustness": robust_out, "files": files,
                                          "params_file": str(out / "pick.toml")})
    summary = {"designs": res.n_evaluated, "seconds": res.seconds, "designs_per_s": rate,
               "kernel_seconds": designer.seconds, "front_size": len(front), "pick": pick,
               "verdict": verdict, "presets": presets,
               "robustness_flagged": None if robust_out is None else robust_out["flagged"],
               "settings": settings}
    write_json_strict(out / "summary.json", summary)

    status = "goal met" if verdict["met"] else (
        f"goal not met: {s.f_target:g} N everywhere needs "
        f"{verdict.get('least_torque_Nm', float('nan')):.3f} N m")
    write_index(out, title="falcon-twin design: Pareto front and pick",
                metrics={"status": status, "designs": res.n_evaluated,
                         "seconds": round(res.seconds, 1), "front": len(front),
                         "pick_rule": rule, "robustness_flagged": summary["robustness_flagged"]},
                tables={"pick": [pick], "presets": [{"label": k, **v}
                                                    for k, v in presets.items()],
                        "robustness": [] if robust_out is None else
                        robust_out["seeds"] + robust_out["leave_one_patient_out"]
                        + robust_out["placement"]})
    log(f"wrote {out / 'pick.toml'}, {out / 'front.json'}, {out / 'pick.json'}, "
        f"{out / 'summary.json'}, {files.get('maps')}, {files.get('fig12')}")
    return summary

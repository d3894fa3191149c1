"""The designer's experiment (``falcon-twin design``): an NSGA-II front of coverage, force in
every direction and size on a pose cloud, a knee-point pick, and one front design saved on
request.

:func:`run_experiment` builds the design space and the :class:`~falcon_twin.optimize.design.
problem.Designer` and runs :func:`run_designer` (the front,
``front.json``, the pick, maps, Fig 12, robustness and the goal's verdict in the results
folder); :func:`save_front_design` saves design K of an existing ``front.json`` with its maps,
evaluated with the front's own settings. Lengths in SI here; the bounds file is in mm and deg.

Files written into the results folder (all JSON strict: non-finite numbers become null):

==================  =======================================================================
file                content
==================  =======================================================================
front.json          the front's designs (index, variables in mm / deg, every field), the
                    design space, the settings, the presets' rows, the verdict, the pick
                    (null when the run FAILED) and ``pick_rejected`` (dense hazard re-check)
archive.npz         every evaluated design (decision vectors SI, fields)
front.png           force vs coverage vs size, the thesis's presets and the pick on them
pick.toml           the pick as a FalconParams file (mm, deg; ``mount_z`` is its z)
pick.json           the pick's figures, the numpy cross-check, the rejected candidates,
                    robustness (with ``notes`` on the cases a user's cloud cannot give)
maps_pick.png       force, cond(J), det A_r and resolution over the cloud for the pick
fig12_pick.png      thesis Fig 12 (usable workspaces) with the cloud drawn inside each
summary.json        run figures (designs, seconds, designs/s), the verdict,
                    ``robustness_flagged`` and ``failed`` (the reason, or null)
index.html          one page with the summary, the pick, the presets, robustness, the plots
design_<k>.toml     front design ``k`` (``index=k``), with ``maps_design_<k>.png`` and
                    ``fig12_design_<k>.png``
==================  =======================================================================
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from falcon_twin import workspace as ws_mod
from falcon_twin.data import synthetic_cloud, to_base_frame
from falcon_twin.experiments.results import write_index, write_json
from falcon_twin.optimize.design.evaluate import point_maps
from falcon_twin.optimize.design.plots import plot_front, plot_maps
from falcon_twin.optimize.design.problem import (
    Designer,
    FrontResult,
    Settings,
    knee_order,
    pack_params,
    run_nsga2,
    torque_verdict,
)
from falcon_twin.optimize.design.report import (
    describe,
    first_hazard_free,
    front_rows,
    load_front,
    numpy_check,
    preset_rows,
    row_vector,
    save_design,
    unit,
)
from falcon_twin.optimize.design.robustness import (
    GROUPS,
    case_clouds,
    robust_order,
    robustness,
)
from falcon_twin.optimize.design.space import DesignSpace, load_space
from falcon_twin.optimize.kernel import set_threads
from falcon_twin.optimize.report import THESIS_OPTIMUM_Z as _THESIS_Z
from falcon_twin.params import FalconParams
from falcon_twin.plots.workspace import plot_workspaces

__all__ = ["run_experiment", "save_front_design", "run_designer", "figures"]

_MAX_CANDIDATES = 600  # pick candidates checked for robustness, nearest the knee first
_MAX_DENSE = 25  # pick candidates given the 1e6-sample hazard re-check, in the pick's order


def _say(stream, line: str) -> None:
    if stream is not None:
        print(line, file=stream)


def _base_frame_cloud(cloud):
    cloud = synthetic_cloud() if cloud is None else cloud
    xyz, R = to_base_frame(cloud)
    return cloud, xyz, R


def run_experiment(
    base: FalconParams,
    *,
    bounds: str | Path | None = None,
    cloud=None,
    designs: int = 20000,
    pop: int = 200,
    focus: int = 10000,
    collapse: float = 0.95,
    seed: int = 0,
    det_margin: float = 0.05,
    force: float = 4.0,
    torque: float | None = None,
    probe: bool = True,
    region_margin: float = 0.025,
    scheduler: str | None = None,
    threads: int | None = None,
    spacing: float | None = None,
    robustness: bool = True,
    progress: bool = True,
    out: str | Path = "results/design",
    index: int | None = None,
    stream=None,
) -> dict:
    """Run the designer on ``base`` (drive, c, s, phi and crank stops kept) over the design
    space of ``bounds`` (a TOML file in mm / deg; None: the default box) on ``cloud`` (a
    PoseCloud; None: the SYNTHETIC cloud): ``designs`` designs in populations of ``pop``, then
    ``focus`` designs of a run focused on the goal (0: none); a design whose coverage falls
    below ``collapse`` (fraction) in a robustness case of ``cloud`` (other seeds or, for a
    tracked cloud, bootstrap clouds of its patients; a left-out patient; a 20 mm misplacement:
    :mod:`~falcon_twin.optimize.design.robustness`) is flagged; ``robustness`` False: no
    robustness case is evaluated, neither for the pick nor for its report. ``det_margin``:
    singularity margin on ``|det A_r|``; ``force``: target force in
    every direction (N); ``torque``: joint torque of the motors (N m; None: the base's drive);
    ``probe``: the platform carries the TRUS probe's weight; ``region_margin``: the hazard
    check's widening of the cloud's box (m); ``scheduler``: a Dask scheduler the evaluations
    run on; ``threads``: local kernel threads; ``spacing``: grid spacing of the Fig 12
    workspaces (m; None: reach / 60). ``index``: also save front design K as
    ``design_K.toml`` with its maps and Fig 12 (as :func:`save_front_design`); a K that cannot
    be on the front raises ``ValueError`` before the run, one beyond the front's size right
    after the search (``front.json`` is written first). Writes the results folder ``out``;
    returns the designer's summary (``front_size`` 0 when no design made the front;
    ``failed``: the reason when no candidate passes the pick's dense hazard re-check, else
    None). Progress lines go to ``stream`` (None: silent)."""
    if designs < 1 or pop < 4 or focus < 0 or designs < pop:
        raise ValueError(f"designs must be >= 1 and >= pop, pop >= 4 and focus >= 0, got "
                         f"designs {designs}, pop {pop}, focus {focus}")
    if not 0 < collapse <= 1:
        raise ValueError(f"collapse must be a fraction in (0, 1], got {collapse}")
    if not force > 0:
        raise ValueError(f"force must be positive (N), got {force}")
    if spacing is not None and not spacing > 0:
        raise ValueError(f"spacing must be positive (m), got {spacing}")
    if index is not None and not 0 <= index < designs + focus:
        raise ValueError(f"index {index} cannot be on the front of a run of {designs + focus} "
                         f"designs (valid: 0..{designs + focus - 1} at most; the front's size "
                         "is known after the search)")
    set_threads(threads)
    cloud, xyz, R = _base_frame_cloud(cloud)
    out = Path(out)
    space = load_space(bounds, base=base)
    if not probe:
        space = dataclasses.replace(space, rules=dataclasses.replace(space.rules, probe=False))
    settings = Settings(det_margin=det_margin, f_target=force, tau_max=torque,
                        region_margin=region_margin)
    client = None
    if scheduler:
        from falcon_twin.optimize.distributed import connect  # deferred: dask

        client = connect(scheduler)
    try:
        designer = Designer(space, xyz, settings, client=client, seed=seed, orientations=R)
        _say(stream, cloud.label())
        _say(stream, f"design space: {', '.join(space.names)}; motors "
                     f"{designer.tau_max:.3f} N m at the joint; "
                     f"{'with' if space.rules.probe else 'without'} the probe's weight")
        summary = run_designer(space, xyz, designer, out, n_designs=designs,
                                      pop_size=pop, seed=seed, progress=progress,
                               robust=robustness, cloud=cloud, focus=focus,
                               collapse=collapse, spacing=spacing, index=index,
                               log=lambda line: _say(stream, line))
    finally:
        if client is not None:
            client.close()
    return summary


def save_front_design(front: str | Path, index: int, *, cloud=None, seed: int = 0,
                      spacing: float | None = None, out: str | Path = "results/design",
                      threads: int | None = None) -> dict:
    """Save design ``index`` of the front in ``front`` (a ``front.json``; no new run) as
    ``out/design_<index>.toml`` with its maps and Fig 12, evaluated with the front's own
    settings (margins, motors, target) on ``cloud`` (None: the SYNTHETIC cloud). Returns
    ``{"row", "params", "path", "files"}``: the design's figures, its FalconParams, the file
    and the figures' paths."""
    if spacing is not None and not spacing > 0:
        raise ValueError(f"spacing must be positive (m), got {spacing}")
    set_threads(threads)
    _, xyz, _ = _base_frame_cloud(cloud)
    out = Path(out)
    space, rows, saved = load_front(front)
    _check_index(index, len(rows))
    # the front's own settings (margins, motors, target), not the caller's
    kw = {f.name: saved[f.name] for f in dataclasses.fields(Settings) if f.name in saved}
    kw["gravity"] = tuple(kw.get("gravity", (0.0, 0.0, -9.81)))
    designer = Designer(space, xyz, Settings(**kw), seed=seed)
    return _save_indexed(out, space, designer, row_vector(space, rows[index]), index, spacing)


def _save_indexed(out: Path, space, designer, x, index: int, spacing) -> dict:
    # design_<index>.toml with its maps and Fig 12: --front FILE --index K and --index K in a run
    path = out / f"design_{index}.toml"
    params = save_design(space, x, path, name=f"design-{index}")
    files = figures(out, space, designer, params, designer.cloud, f"design_{index}", spacing)
    return {"row": designer.evaluate_params(params), "params": params, "path": path,
            "files": files}


def _check_index(index: int | None, n: int) -> None:
    if index is not None and not 0 <= index < n:
        raise ValueError(f"index {index} is not on the front (0..{n - 1}: {n} designs)")


def figures(out: Path, space, designer, params, cloud_xyz, label,
            spacing: float | None = None) -> dict:
    """``maps_<label>.png`` (force, cond(J), det A_r and resolution over the cloud) and
    ``fig12_<label>.png`` (thesis Fig 12: the presets' and ``params``' usable workspaces with
    the cloud inside each, grid ``spacing`` m) in ``out``; returns their paths (``maps``,
    ``fig12``) and any workspace that could not be sampled (``workspace_errors``)."""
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
            ws = ws_mod.sample(p, spacing=spacing)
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
                 progress: bool = False, robust: bool = True, cloud=None,
                 focus: int = 10000, collapse: float = 0.95, spacing: float | None = None,
                 index: int | None = None, log=print) -> dict:
    """NSGA-II over ``space`` on the cloud ``cloud_xyz`` (base frame, m; ``cloud``: the
    PoseCloud it comes from, whose patients the robustness cases use; None: the SYNTHETIC
    cloud) with ``designer``, the front and its figure, the pick and its files in ``out`` (the
    table in the module docstring; every JSON strict: non-finite numbers become null). Lines go
    to ``log``. Returns the summary written to ``summary.json``.

    The pick: the front's candidates in the knee order (:func:`~falcon_twin.optimize.design.
    problem.knee_order`); with ``robust``, those keeping ``collapse`` coverage in every
    robustness case first (:func:`~falcon_twin.optimize.design.robustness.robust_order`); the
    first of them with no other-mode configuration within its joint ranges in 1e6 samples of
    the covered region (:func:`~falcon_twin.optimize.design.report.first_hazard_free`, the
    issue's constraint; the rejected ones are listed). When none of the first 25 passes, the
    run FAILED: ``summary["failed"]`` says why, no pick is written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cloud = synthetic_cloud() if cloud is None else cloud
    cloud_label = cloud.label()
    initial = [space.vector(FalconParams.preset(n), _THESIS_Z) for n in ("original", "optimized")]
    res: FrontResult = run_nsga2(designer, n_designs=n_designs, pop_size=pop_size, seed=seed,
                                 initial=initial, progress=progress, focus=focus)
    rate = res.n_evaluated / res.seconds if res.seconds > 0 else float("nan")
    log(f"NSGA-II: {res.n_evaluated} designs ({res.extra['main_designs']} on the front's "
        f"three objectives, {res.extra['focus_designs']} focused on the goal) in "
        f"{res.seconds:.1f} s ({rate:.0f} designs/s, kernel {designer.seconds:.1f} s), "
        f"{len(res.front)} on the front")
    front = res.table
    rows = front_rows(front, space.names)
    s = designer.settings
    settings = {**dataclasses.asdict(s), "tau_max_Nm": designer.tau_max,
                "n_points": len(designer.cloud), "cloud": cloud_label}
    verdict = torque_verdict(front)
    np.savez_compressed(out / "archive.npz", **{k2: np.asarray(v) for k2, v in res.archive.items()})
    presets = preset_rows(designer)
    front_json = {"space_toml": space.to_toml(), "base_toml": space.base.to_toml(),
                  "rules": dataclasses.asdict(space.rules), "settings": settings, "front": rows,
                  "presets": presets, "pick": None, "verdict": verdict}
    if index is not None and not 0 <= index < len(front):
        write_json(out / "front.json", front_json)
        _check_index(index, len(front))  # raises; the front is saved for --front FILE --index
    if not len(front):
        return _failed(out, "the front is empty: every design evaluated violates the hazard "
                       "constraint or covers no pose", res, front_json, presets, log)
    order, rule = knee_order(front)
    if robust:
        cases, notes = case_clouds(cloud)
        for note in notes:
            log(f"robustness: {note}")
        n_cand = min(len(order), _MAX_CANDIDATES)
        log(f"robustness of the {n_cand} pick candidates ({len(cases)} cases: "
            + ", ".join(f"{n} {g}" for g, n in _case_counts(cases).items()) + ")...")
        order, worst, n_hold = robust_order(designer, front, order, collapse=collapse,
                                            cases=cases, max_candidates=_MAX_CANDIDATES)
    else:
        worst, n_hold = None, None
        rule += "; robustness not checked (--no-robustness)"
    log(f"dense hazard re-check (1e6 samples) of the pick candidates in order, at most "
        f"{_MAX_DENSE}...")
    k, hazard, rejected = first_hazard_free(space, front, order, designer.cloud,
                                            s.region_margin, max_checks=_MAX_DENSE)
    for r in rejected:
        log(f"  front #{r['index']} rejected: {r['reason']}")
    failed = None
    if k is None:
        failed = (f"none of the {len(rejected)} pick candidates checked (of {len(order)}; at "
                  f"most {_MAX_DENSE} are) passes the dense hazard re-check: each has "
                  "configurations of the other assembly mode within its joint ranges in the "
                  "covered region (front.json 'pick_rejected')")
    else:
        j = int(np.flatnonzero(order == k)[0])
        dense_note = (f"{len(rejected)} before it rejected by the dense hazard re-check"
                      if rejected else "it passes the dense hazard re-check")
        if robust and j < n_hold:
            rule += (f"; of those {n_hold} keep >= {collapse:.0%} coverage in every robustness "
                     f"case: the pick is the first of them by the knee rule ({dense_note})")
        elif robust:
            rule += (f"; none that passes the dense hazard re-check keeps {collapse:.0%} "
                     f"coverage in every robustness case: the pick is the one with the best "
                     f"worst case ({worst[j]:.1%}; {dense_note}), FLAGGED")
        else:
            rule += f" ({dense_note})"
    pick_info = None if k is None else {
        "index": k, "rule": rule,
        "robust_worst_coverage": None if worst is None else float(worst[j])}
    front_json["pick"] = pick_info
    front_json["pick_rejected"] = rejected
    write_json(out / "front.json", front_json)
    fig = plot_front(front, out / "front.png", archive=res.archive, presets=presets, pick=k,
                     title=f"Designer's front: {res.n_evaluated} designs, NSGA-II; "
                           f"motors {designer.tau_max:.3f} N m; {cloud_label}")
    log(f"front: {fig}")
    for label, r in presets.items():
        log(f"{label}: " + describe(r))
    _log_verdict(log, verdict, s, designer)
    summary = {"designs": res.n_evaluated, "seconds": res.seconds, "designs_per_s": rate,
               "kernel_seconds": designer.seconds, "front_size": len(front), "pick": None,
               "pick_rejected": rejected, "failed": failed, "verdict": verdict,
               "presets": presets, "robustness_flagged": None, "settings": settings}
    if failed:
        summary = _failed(out, failed, res, front_json, presets, log)
        _save_index_of_run(out, space, designer, res, index, spacing, log)
        return summary
    params = save_design(space, res.x(k), out / "pick.toml", name="design-pick")
    pick = {**pick_info, **rows[k]}
    files = figures(out, space, designer, params, designer.cloud, "pick", spacing)
    check = numpy_check(params, designer.cloud, designer, hazard=hazard)
    robust_out = robustness(space, s, params, cloud=cloud, collapse=collapse) if robust else None
    log(f"pick (front #{k}, {rule}): " + ", ".join(
        f"{n}={rows[k][f'{n}_{unit(n)}']:.1f} {unit(n)}" for n in space.names))
    log("  " + describe(rows[k]))
    log(f"  numpy cross-check: {check}")
    if robust_out is not None:
        log(f"robustness: worst coverage {robust_out['worst_coverage']:.2%} "
            f"({robust_out['worst_case']}), worst force {robust_out['worst_force_min_N']:.2f} N"
            + ("; FLAGGED: coverage collapses" if robust_out["flagged"] else ""))
    write_json(out / "pick.json", {"pick": pick, "numpy_check": check, "rejected": rejected,
                                   "robustness": robust_out, "files": files,
                                   "params_file": str(out / "pick.toml")})
    summary.update(pick=pick, robustness_flagged=None if robust_out is None
                   else robust_out["flagged"])
    write_json(out / "summary.json", summary)
    status = "goal met" if verdict["met"] else (
        f"goal not met: {s.f_target:g} N everywhere needs "
        f"{verdict.get('least_torque_Nm', float('nan')):.3f} N m")
    write_index(out, title="falcon-twin design: Pareto front and pick",
                metrics={"status": status, "designs": res.n_evaluated,
                         "seconds": round(res.seconds, 1), "front": len(front),
                         "pick_rule": rule, "robustness_flagged": summary["robustness_flagged"],
                         "robustness_notes": "; ".join(robust_out["notes"]) if robust_out
                         else "not checked"},
                tables={"pick": [pick], "presets": [{"label": k2, **v}
                                                    for k2, v in presets.items()],
                        "rejected": rejected,
                        "robustness": [] if robust_out is None else
                        [c for g in GROUPS.values() for c in robust_out[g]]})
    log(f"wrote {out / 'pick.toml'}, {out / 'front.json'}, {out / 'pick.json'}, "
        f"{out / 'summary.json'}, {files.get('maps')}, {files.get('fig12')}")
    _save_index_of_run(out, space, designer, res, index, spacing, log)
    return summary


def _save_index_of_run(out, space, designer, res: FrontResult, index, spacing, log) -> None:
    # --index K in a run: the front's design K, saved also when the pick FAILED
    if index is None:
        return
    saved = _save_indexed(out, space, designer, res.x(index), index, spacing)
    log(f"front #{index}: " + describe(saved["row"]))
    log(f"wrote {saved['path']}, {saved['files'].get('maps')}, {saved['files'].get('fig12')}")


def _failed(out: Path, reason: str, res: FrontResult, front_json: dict, presets: dict,
            log) -> dict:
    # a run without a pick: front.json (with the rejected candidates), summary.json and the
    # index page say FAILED and why; no pick.toml, pick.json or maps
    front_json = {**front_json, "failed": reason}
    write_json(out / "front.json", front_json)
    log(f"FAILED: {reason}; no pick written")
    rate = res.n_evaluated / res.seconds if res.seconds > 0 else float("nan")
    summary = {"designs": res.n_evaluated, "seconds": res.seconds, "designs_per_s": rate,
               "front_size": len(res.front), "pick": None,
               "pick_rejected": front_json.get("pick_rejected", []), "failed": reason,
               "verdict": front_json["verdict"], "presets": presets,
               "robustness_flagged": None, "settings": front_json["settings"]}
    write_json(out / "summary.json", summary)
    write_index(out, title="falcon-twin design: Pareto front, FAILED",
                metrics={"status": f"FAILED: {reason}", "designs": res.n_evaluated,
                         "front": len(res.front)},
                tables={"rejected": summary["pick_rejected"],
                        "presets": [{"label": k, **v} for k, v in presets.items()]})
    return summary


def _case_counts(cases) -> dict[str, int]:
    counts: dict[str, int] = {}
    for label, _ in cases:
        g = GROUPS[label.split()[0]].replace("_", " ")
        counts[g] = counts.get(g, 0) + 1
    return counts


def _log_verdict(log, verdict: dict, s: Settings, designer: Designer) -> None:
    if verdict["met"]:
        log(f"GOAL MET by {verdict['n_meeting']} front designs (coverage >= 99 %, >= 4 N in "
            "every direction at every covered pose, a + b <= 300 mm)")
        return
    extra = (f"; the least joint torque that gives {s.f_target:g} N at every covered pose "
             f"among the {verdict['n_geometric']} front designs with coverage >= 99 % and "
             f"a + b <= 300 mm: {verdict.get('least_torque_Nm', float('nan')):.3f} N m "
             f"(front #{verdict.get('least_torque_index')}; the motors give "
             f"{designer.tau_max:.3f} N m); best force there "
             f"{verdict.get('best_force_N', float('nan')):.2f} N"
             if verdict["n_geometric"] else "; no front design covers 99 % with a + b "
             "<= 300 mm")
    log("GOAL NOT MET on this front" + extra)

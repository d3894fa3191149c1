"""Side-by-side report of optimisation winners and the thesis's reported optimum.

For each design: the lengths and ``z``, points reached by the inverse model with no joint
ranges and the mean eq 44 over them (Algorithm 1 as the thesis states it, the faithful mode),
points reached within the joint ranges (the well-posed and designer's count), good points
(well-posed count), mean manipulability (eq 44) over reached points, mean ``1/cond(J)`` over
good points, the smallest ``|det A_r|`` over the reached points of the cloud, and the usable
workspace's extents and volume (:mod:`falcon_twin.workspace`, Fig 12).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from falcon_twin import workspace as ws_mod
from falcon_twin.jsonio import write_json
from falcon_twin.optimize.cost import cost_details
from falcon_twin.optimize.search import DEFAULT_DET_MARGIN
from falcon_twin.params import FalconParams

__all__ = ["THESIS_OPTIMUM_Z", "thesis_optimum", "design_row", "format_rows", "write_report"]

#: the z shift of the thesis's optimum: printed 10 mm, meant 100 mm (ERRATA E10)
THESIS_OPTIMUM_Z = 0.100
_MM = 1e-3


def thesis_optimum(base: FalconParams) -> FalconParams:
    """The thesis's reported optimum (section 4.4: a = b = 140, d = 30, r = 90, pv0 = 50 mm)
    on ``base``'s other fields, as the searches use them."""
    return base.replace(a=0.140, b=0.140, d=0.030, r=0.090, pv0=0.050, name="optimized")


def design_row(label: str, params: FalconParams, z: float, cloud_xyz, *,
               det_margin: float = DEFAULT_DET_MARGIN, workspace: bool = True) -> dict:
    """All the numbers of one design (lengths in mm, extents in mm, volume in litres)."""
    d = cost_details(params, cloud_xyz, z, det_margin=det_margin)
    f = cost_details(params, cloud_xyz, z, wellposed=False, joint_limits=False)
    row = {"label": label, "a_mm": params.a / _MM, "b_mm": params.b / _MM,
           "d_mm": params.d / _MM, "r_mm": params.r / _MM, "pv0_mm": params.pv0 / _MM,
           "z_mm": z / _MM, "n_points": d.n_points, "reached_no_limits": f.reached,
           "reached_no_limits_fraction": f.reached / f.n_points,
           "mean_w_no_limits": f.mean_w, "reached": d.reached,
           "reached_fraction": d.reached / d.n_points, "good": d.good,
           "good_fraction": d.good / d.n_points, "mean_w": d.mean_w,
           "mean_inv_cond_good": d.mean_inv_cond, "min_abs_det_Ar": d.min_abs_det,
           "det_margin": det_margin}
    if workspace:
        try:
            ws = ws_mod.sample(params)
            ext = ws.extents()
            row["workspace_extents_mm"] = {k: [v[0] / _MM, v[1] / _MM] for k, v in ext.items()}
            row["workspace_volume_L"] = ws.volume * 1e3
            row["_workspace"] = ws
        except ValueError as exc:
            row["workspace_error"] = str(exc)
    return row


def _fmt(v, spec):
    if isinstance(v, float) and not np.isfinite(v):
        return "n/a"
    return format(v, spec)


def format_rows(rows: list[dict]) -> str:
    """A plain-text table, one column per design."""
    lines = []
    fields = [("a [mm]", "a_mm", ".1f"), ("b [mm]", "b_mm", ".1f"), ("d [mm]", "d_mm", ".1f"),
              ("r [mm]", "r_mm", ".1f"), ("pv0 [mm]", "pv0_mm", ".1f"), ("z [mm]", "z_mm", ".1f"),
              ("reached, no ranges", "reached_no_limits", "d"),
              ("reached, no ranges [%]", "reached_no_limits_fraction", ".2%"),
              ("mean w, no ranges", "mean_w_no_limits", ".4g"),
              ("reached, in ranges", "reached", "d"),
              ("reached, in ranges [%]", "reached_fraction", ".2%"),
              ("good points", "good", "d"), ("good [%]", "good_fraction", ".2%"),
              ("mean w, in ranges", "mean_w", ".4g"),
              ("mean 1/cond(J), good", "mean_inv_cond_good", ".4f"),
              ("min |det A_r|, reached", "min_abs_det_Ar", ".3g")]
    width = max(14, *(len(r["label"]) for r in rows))
    lines.append(f"{'':<24}" + "".join(f"{r['label']:>{width + 2}}" for r in rows))
    for title, key, spec in fields:
        lines.append(f"{title:<24}" + "".join(f"{_fmt(r[key], spec):>{width + 2}}"
                                               for r in rows))
    for axis in "xyz":
        cells = []
        for r in rows:
            e = r.get("workspace_extents_mm")
            cells.append("n/a" if e is None else f"[{e[axis][0]:.0f}, {e[axis][1]:.0f}]")
        lines.append(f"{'workspace ' + axis + ' [mm]':<24}" + "".join(f"{c:>{width + 2}}"
                                                                   for c in cells))
    cells = [_fmt(r.get("workspace_volume_L", float("nan")), ".2f") for r in rows]
    lines.append(f"{'workspace volume [L]':<24}" + "".join(f"{c:>{width + 2}}" for c in cells))
    for r in rows:
        if "workspace_error" in r:
            lines.append(f"{r['label']}: workspace: {r['workspace_error']}")
    return "\n".join(lines)


def write_report(rows: list[dict], path: str | Path, *, header: str = "") -> Path:
    """Write ``rows`` as JSON (``path``) and as text beside it (``.txt``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]
    write_json(path, {"header": header, "designs": clean})
    path.with_suffix(".txt").write_text((header + "\n\n" if header else "") + format_rows(rows)
                                        + "\n")
    return path

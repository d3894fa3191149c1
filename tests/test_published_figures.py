"""Figures the docs publish, reproduced by a run and compared with the page itself (so a
regenerated page and the code cannot drift apart): the optimisation report's fixed designs
(cheap) and, marked slow, the guidance table. The other long runs have their own files:
tests/test_demo.py (the Fig 19 table), tests/test_sysid.py (the sysid table)."""

import re

import numpy as np
import pytest

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize.report import THESIS_OPTIMUM_Z, design_row, thesis_optimum
from falcon_twin.params import FalconParams


def _optimize_report() -> dict[str, dict[str, str]]:
    """docs/optimisation.md's ``figures:optimize`` block (``falcon-twin optimize``'s report on
    the SYNTHETIC cloud): column label -> row title -> cell."""
    from repo_scripts import docs_figures

    body = re.search(r"```text\n(.*?)```", docs_figures.published("optimize"), re.S).group(1)
    lines = body.rstrip("\n").split("\n")
    labels = re.split(r"\s{2,}", lines[0].strip())
    table: dict[str, dict[str, str]] = {label: {} for label in labels}
    for line in lines[1:]:
        title = line[:24].strip()
        cells = re.split(r"\s{2,}", line[24:].strip())
        assert len(cells) == len(labels), line
        for label, cell in zip(labels, cells, strict=True):
            table[label][title] = cell
    return table


@pytest.mark.parametrize("label", ["original (z=100)", "thesis optimum"])
def test_optimize_report_of_the_fixed_designs(label):
    """The two columns that need no search (the original at z = 100 mm and the thesis's
    optimum, ERRATA E10's z): point counts exact, the means to the printed digits. (The
    winners' columns need the full Table 2 search; the workspace rows take minutes.)"""
    base = FalconParams.preset("original")
    params, z = ((base, 0.100) if label.startswith("original")
                 else (thesis_optimum(base), THESIS_OPTIMUM_Z))
    pub = _optimize_report()[label]
    row = design_row(label, params, z, default_cloud_xyz(), workspace=False)
    for title, key in (("reached, no ranges", "reached_no_limits"),
                       ("reached, in ranges", "reached"), ("good points", "good")):
        assert row[key] == int(pub[title]), title
    for title, key in (("mean w, no ranges", "mean_w_no_limits"),
                       ("mean w, in ranges", "mean_w"),
                       ("mean 1/cond(J), good", "mean_inv_cond_good"),
                       ("min |det A_r|, reached", "min_abs_det_Ar")):
        want = float(pub[title])
        # printed to 3-4 significant digits: half a unit of the last one
        digits = len(re.sub(r"e.*|^0\.0*|\.", "", pub[title]))
        assert row[key] == pytest.approx(want, rel=0.5 * 10.0 ** (1 - digits) * 1.01), title
    for title in ("a [mm]", "b [mm]", "d [mm]", "r [mm]", "pv0 [mm]", "z [mm]"):
        key = title.split()[0] + "_mm"
        assert np.isclose(row[key], float(pub[title]), atol=0.05), title


@pytest.fixture(scope="module")
def guidance_run(tmp_path_factory):
    """``falcon-twin guidance`` with its defaults (both robots, four modes, the 12-core plan,
    operator seed 0): 38 s of CPU, 1-5 min of wall time on the shared 2-core machine."""
    import contextlib
    import io
    import json

    from falcon_twin.cli import main

    out = tmp_path_factory.mktemp("guidance")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["guidance", "--out", str(out)])
    return rc, buf.getvalue(), json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
def test_guidance_reproduces_the_published_table(guidance_run):
    """docs/guidance.md's table (``figures:guidance``, written by scripts/docs_figures.py from
    such a run) from a fresh run: every robot and mode, errors within 5 % (+0.005 mm), time per
    target within 0.03 s, clearance within 0.05 mm, the transparent bias within 0.03 mm; the
    command exits 0 with every check passed."""
    from repo_scripts import docs_figures

    rc, out, m = guidance_run
    assert rc == 0, out
    assert m["seed"] == 0 and m["encoder"] == "quadrature"
    body = docs_figures.published("guidance")
    rows = docs_figures.table_rows(body)
    assert len(rows) == sum(len(e["modes"]) for e in m["robots"].values())
    for robot, mode, mean, mx, per_target, clearance in rows:
        got = m["robots"][robot]["modes"][mode]
        assert got["error_mean_mm"] == pytest.approx(float(mean), rel=0.05, abs=0.005), \
            (robot, mode)
        assert got["error_max_mm"] == pytest.approx(float(mx), rel=0.05, abs=0.005), \
            (robot, mode)
        assert got["time_per_target_mean_s"] == pytest.approx(float(per_target), abs=0.03)
        assert got["region_clearance_mm"] == pytest.approx(float(clearance), abs=0.05)
    bias = dict(re.findall(r"(\w+) ([\d.]+) mm", body.split("operator's bias:")[1]))
    for robot, checks in m["checks"].items():
        assert checks["transparent_bias_mm"] == pytest.approx(float(bias[robot]), abs=0.03)
        assert all(v for k, v in checks.items() if isinstance(v, bool)), (robot, checks)

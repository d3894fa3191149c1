"""Figures the docs publish, reproduced by a run and compared with the page itself (so a
regenerated page and the code cannot drift apart): every column of the optimisation report,
the designer's pick, its robustness cases and the presets, the front's strongest and
least-torque designs, the guidance spring alone, and,
marked slow, the guidance table with the force capacity. The other long runs have their own
files: tests/test_demo.py (the Fig 19 table), tests/test_sysid.py (the sysid table),
tests/test_optimize_faithful.py (the faithful winner from the full Table 2),
tests/test_experiments_dynamics.py and tests/test_experiments_design.py (validate-dynamics,
design-pid), tests/test_direction_observer.py and tests/test_hil_operator.py (the
co-simulation tables)."""

import re
from pathlib import Path

import numpy as np
import pytest

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize.report import (
    THESIS_OPTIMUM_Z,
    design_row,
    format_rows,
    thesis_optimum,
)
from falcon_twin.params import FalconParams

#: the designs the docs publish figures of (models/designs/)
DESIGNS = Path(__file__).parents[1] / "models" / "designs"


def optimize_report() -> dict[str, dict[str, str]]:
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


def _published_design(pub: dict[str, str]) -> tuple[FalconParams, float]:
    """The design of a report column: Table 1's original with the column's printed lengths
    (mm, 0.1 mm digits) and z, metres."""
    mm = {k: float(pub[f"{k} [mm]"]) * 1e-3 for k in ("a", "b", "d", "r", "pv0", "z")}
    z = mm.pop("z")
    return FalconParams.preset("original").replace(**mm), z


@pytest.mark.parametrize("label", ["original (z=100)", "thesis optimum", "faithful winner",
                                   "well-posed winner"])
def test_optimize_report_columns(label):
    """Every column of the report, workspace rows included, from its design: the original at
    z = 100 mm and the thesis's optimum (ERRATA E10's z) are fixed designs and the faithful
    winner is a Table 2 point (its printed lengths are exact; that the search picks it is
    tests/test_optimize_faithful.py's full Table 2 run, slow): their column as
    ``format_rows`` prints it equals the page's, cell for cell. The well-posed winner is
    printed to 0.1 mm, which moves its figures by up to 0.15 %: counts exact, the rest within
    0.3 % (0.5 mm on the extents); the polish that finds it is not rerun here. About 4 s a
    column (the workspace at its default spacing)."""
    base = FalconParams.preset("original")
    pub = optimize_report()[label]
    if label.startswith("original"):
        params, z = base, 0.100
    elif label == "thesis optimum":
        params, z = thesis_optimum(base), THESIS_OPTIMUM_Z
    else:
        params, z = _published_design(pub)
    row = design_row(label, params, z, default_cloud_xyz())
    fresh = {line[:24].strip(): line[24:].strip()
             for line in format_rows([row]).split("\n")[1:]}
    assert set(fresh) == set(pub)
    if label != "well-posed winner":
        assert fresh == pub
        return
    for title in ("reached, no ranges", "reached, in ranges", "good points"):
        assert fresh[title] == pub[title], title
    for title in ("mean w, no ranges", "mean w, in ranges", "mean 1/cond(J), good",
                  "min |det A_r|, reached", "workspace volume [L]"):
        assert float(fresh[title]) == pytest.approx(float(pub[title]), rel=3e-3), title
    for axis in "xyz":
        title = f"workspace {axis} [mm]"
        got = row["workspace_extents_mm"][axis]
        want = [float(v) for v in pub[title].strip("[]").split(",")]
        assert got == pytest.approx(want, abs=1.0), title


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
    # docs/guidance.md, "The optimized robot is weak for its size": 5.5 N and 1.7 N
    for robot, capacity in (("original", 5.5), ("optimized", 1.7)):
        got = m["robots"][robot]["force_capacity_N"]["min_over_targets"]
        assert got == pytest.approx(capacity, abs=0.05), robot
    bias = dict(re.findall(r"(\w+) ([\d.]+) mm", body.split("operator's bias:")[1]))
    for robot, checks in m["checks"].items():
        assert checks["transparent_bias_mm"] == pytest.approx(float(bias[robot]), abs=0.03)
        assert all(v for k, v in checks.items() if isinstance(v, bool)), (robot, checks)


def test_guidance_spring_alone_leaves_the_published_share_of_the_bias(tmp_path):
    """docs/guidance.md: ``falcon-twin guidance --mode guidance --guidance-integral 0`` (the
    3000 N/m spring against the 300 N/m hand, both robots, operator seed 0) leaves 0.81 mm
    mean / 0.90 mm max on the original and 0.84 / 1.04 mm on the optimized robot (to the
    printed digits); about 14 s of CPU."""
    import contextlib
    import io
    import json

    from falcon_twin.cli import main

    with contextlib.redirect_stdout(io.StringIO()) as buf:
        rc = main(["guidance", "--mode", "guidance", "--guidance-integral", "0",
                   "--no-run-logs", "--quiet", "--out", str(tmp_path)])
    assert rc == 0, buf.getvalue()
    m = json.loads((tmp_path / "metrics.json").read_text())
    for robot, mean, mx in (("original", 0.81, 0.90), ("optimized", 0.84, 1.04)):
        got = m["robots"][robot]["modes"]["guidance"]
        assert got["error_mean_mm"] == pytest.approx(mean, abs=0.006), robot
        assert got["error_max_mm"] == pytest.approx(mx, abs=0.006), robot


@pytest.fixture(scope="module")
def designer():
    """The designer of ``falcon-twin design``'s default run: default space and settings, the
    SYNTHETIC cloud in the base frame."""
    from falcon_twin.data import synthetic_cloud, to_base_frame
    from falcon_twin.optimize.design import Designer, Settings, load_space

    xyz, _ = to_base_frame(synthetic_cloud())
    return Designer(load_space(), xyz, Settings())


def test_designers_pick_and_the_presets_give_the_published_figures(designer):
    """docs/optimisation.md's designer figures of the shipped pick (models/designs/pick.toml,
    from ``falcon-twin design``'s default run) and of the thesis's robots, evaluated as that
    run evaluates them (default settings, the SYNTHETIC cloud in the base frame): coverage
    99.99 %, force >= 0.81 N (median 2.69 N), 0.52 mm per count, 1/cond >= 0.11, reach
    289 mm, footprint 318 mm, no other-mode sample (of the default 4096; the run's 1e6
    re-check is not repeated), the robustness cases; original 68.8 % and optimized 49.6 % at
    z = 100 mm, 91.6 % at its best z = 145 mm; both negative worst-pose forces. To the printed
    digits; about 3 s of CPU."""
    from falcon_twin.optimize.design.report import preset_rows
    from falcon_twin.optimize.design.robustness import robustness

    pick = FalconParams.load(DESIGNS / "pick.toml")
    for name, mm in (("a", 95.3), ("b", 173.8), ("d", 10.1), ("r", 58.7), ("pv0", 24.2),
                     ("mount_z", 165.6)):
        assert getattr(pick, name) * 1e3 == pytest.approx(mm, abs=0.05), name
    assert np.degrees(pick.theta2_rel_range[1]) == pytest.approx(158.9, abs=0.05)
    row = designer.evaluate_params(pick)
    assert row["coverage"] * 100 == pytest.approx(99.99, abs=0.005)
    assert row["force_min_N"] == pytest.approx(0.81, abs=0.005)
    assert row["force_median_N"] == pytest.approx(2.69, abs=0.005)
    assert row["step_mm"] == pytest.approx(0.52, abs=0.005)
    assert row["inv_cond_min"] == pytest.approx(0.11, abs=0.005)
    assert row["reach_mm"] == pytest.approx(289, abs=0.5)
    assert row["footprint_mm"] == pytest.approx(318, abs=0.5)
    assert row["hazard_count"] == 0
    # the robustness cases the run checks the pick on (5 other seeds, each patient left out,
    # +-20 mm misplacements): worst 95.2 % (patient 5 left out), force >= 0.36 N when moved
    robust = robustness(designer.space, designer.settings, pick)
    assert robust["worst_coverage"] * 100 == pytest.approx(95.2, abs=0.05)
    assert robust["worst_case"] == "patient 5 left out"
    assert robust["summary"]["placement"]["force_min_N"] == pytest.approx(0.36, abs=0.005)
    presets = preset_rows(designer)
    for label, coverage in (("original (z = 100 mm)", 68.8), ("optimized (z = 100 mm)", 49.6),
                            ("optimized (best z = 145 mm)", 91.6)):
        assert presets[label]["coverage"] * 100 == pytest.approx(coverage, abs=0.05), label
    assert presets["original (z = 100 mm)"]["force_min_N"] < 0
    assert presets["optimized (z = 100 mm)"]["force_min_N"] < 0


def test_the_fronts_least_torque_and_strongest_designs_give_the_published_figures(designer):
    """docs/optimisation.md's verdict on the default run's front: no design covering >= 99 %
    with a + b <= 300 mm renders 4 N; the strongest renders 1.71 N, the least torque that
    would give 4 N is 0.68 N m. The two front designs behind them are shipped
    (models/designs/strongest.toml, least_torque.toml, saved with ``falcon-twin design --front
    FILE --index N``) and evaluated here as the run evaluates them; the search that found them
    (30,000 designs, 1-2 min) is not repeated."""
    strongest = designer.evaluate_params(FalconParams.load(DESIGNS / "strongest.toml"))
    least = designer.evaluate_params(FalconParams.load(DESIGNS / "least_torque.toml"))
    for row in (strongest, least):
        assert row["coverage"] >= 0.99 and row["a_plus_b_mm"] <= 300.0, row
        assert row["hazard_count"] == 0 and 0 < row["force_min_N"] < 4.0, row
    assert strongest["force_min_N"] == pytest.approx(1.71, abs=0.005)
    assert least["torque_needed_Nm"] == pytest.approx(0.68, abs=0.005)
    assert least["torque_needed_Nm"] <= strongest["torque_needed_Nm"]
    assert least["force_min_N"] <= strongest["force_min_N"]

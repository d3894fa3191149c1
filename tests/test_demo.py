"""The main job, ``falcon-twin demo`` (the README's first command), with its real defaults: exit
status, printed verdict, metrics file, and the figures docs/control.md publishes (its
``figures:ellipse`` block, written by scripts/docs_figures.py from such a run)."""

import json
import re

import pytest
from repo_scripts import docs_figures

from falcon_twin.cli import main

#: how far a fresh run may be from a published figure: the docs print RMSE to 0.01 mm and the
#: lag to 0.1 ms; the simulation is deterministic on one machine (same figures to the printed
#: digit on the development machine), the margin is for other builds of MuJoCo and numba
RMSE_TOL = dict(rel=0.05, abs=0.02)  # mm
LAG_TOL = dict(rel=0.05, abs=0.2)  # ms


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """One ``falcon-twin demo`` into a temporary folder (40 s wall at load 2 on 2 cores)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("demo")
    buf, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(err):
        rc = main(["demo", "--out", str(out)])
    # the default shows a bar of the six cases as they finish over the cores (--quiet: none,
    # tests/test_cli.py's ellipse case)
    assert re.search(r"ellipse: +100%\|.*6/6", err.getvalue()), err.getvalue()
    return rc, buf.getvalue(), out


def _published():
    rows = docs_figures.table_rows(docs_figures.published("ellipse"))
    table = {}
    for label, enc, rmse, lag in rows:
        xyz = [float(v) for v in rmse.split("/")]  # a FAILED row would not parse: published
        table[label] = (enc, xyz, float(lag))      # figures are of a run that passed
    return table


@pytest.mark.slow
def test_demo_exits_0_prints_every_case_and_writes_its_results(demo_run):
    rc, out, folder = demo_run
    assert rc == 0, out
    assert "FAILED" not in out, out
    m = json.loads((folder / "metrics.json").read_text())
    assert m["status"] == "ok" and m["backend"] == "sim"
    assert m["periods"] == 1.0 and m["control_period_s"] == 1e-3
    labels = [c["case"]["label"] for c in m["cases"]]
    assert labels == ["original P", "original PD", "original PID", "optimized P",
                      "optimized PID", "original PID single-channel observer"]
    for c in m["cases"]:
        assert c["status"] == "ok", c
        label = c["case"]["label"]
        # the report's row: the case, RMSE x y z (2 decimals), lag; then the estimate's error
        row = re.search(rf"^\s+{re.escape(label)}\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)",
                        out, re.M)
        assert row, (label, out)
        assert [float(v) for v in row.groups()[:3]] == pytest.approx(
            [c["rmse_mm"][a] for a in "xyz"], abs=0.006)
        log = folder / (label.replace(" ", "_") + ".csv.gz")
        assert log.stat().st_size > 10_000, log
    for name in ("index.html", "fig19_tracking.png", "ellipse_xy.png"):
        assert (folder / name).stat().st_size > 1000, name
    assert "original PID vs P: lag" in out and "% less" in out


@pytest.mark.slow
def test_demo_reproduces_the_published_ellipse_table(demo_run):
    """Every row of docs/control.md's Fig 19 table, from a fresh run: RMSE per axis within 5 %
    (+0.02 mm), lag within 5 % (+0.2 ms), the same encoders; no row more, none less."""
    _, _, folder = demo_run
    m = json.loads((folder / "metrics.json").read_text())
    table = _published()
    assert sorted(table) == sorted(c["case"]["label"] for c in m["cases"])
    for c in m["cases"]:
        enc, xyz, lag = table[c["case"]["label"]]
        assert c["encoder_mode"] == enc
        got = [c["rmse_mm"][a] for a in "xyz"]
        for g, want in zip(got, xyz, strict=True):
            assert g == pytest.approx(want, **RMSE_TOL), (c["case"]["label"], got, xyz)
        assert 1e3 * c["lag_mean_s"] == pytest.approx(lag, **LAG_TOL), c["case"]["label"]
    # what the demo prints as its verdict on the thesis: D cuts the lag a little, I most of it
    cmp = m["comparison"]
    assert 3.0 < cmp["original PD vs P"]["lag_reduction_percent"] < 15.0
    assert cmp["original PID vs P"]["lag_reduction_percent"] > 85.0
    assert cmp["optimized PID vs P"]["lag_reduction_percent"] > 85.0

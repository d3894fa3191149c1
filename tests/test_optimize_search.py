"""Algorithm 1's search: grid files, selection rules, refinement, the well-posed polish, the
Dask distributed mode, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import strict_json

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize import (
    TABLE2,
    TABLE3,
    Grid,
    GridFormatError,
    SearchResult,
    grid_search,
    load_grid,
    refine_grid,
    resolve_grid,
)
from falcon_twin.optimize.cost import cost_details
from falcon_twin.params import FalconParams

BASE = FalconParams.preset("original")


@pytest.fixture(scope="module")
def cloud():
    return default_cloud_xyz()[::10]


def test_table_presets_have_the_thesis_sizes():
    assert TABLE2.size == 196_020 and TABLE2.shape == (10, 11, 3, 11, 9, 6)
    assert TABLE3.size == 648
    assert TABLE2.a[0] == pytest.approx(0.060) and TABLE2.z[-1] == pytest.approx(0.600)


def test_grid_files(tmp_path):
    toml = tmp_path / "g.toml"
    toml.write_text('name = "mine"\na = {min = 100, max = 120, step = 10}\nb = [140, 160]\n'
                    "d = 20\nr = {min = 80, max = 90, step = 5}\npv0 = [40]\nz = [100, 150]\n")
    g = load_grid(toml)
    assert g.name == "mine" and g.shape == (3, 2, 1, 3, 1, 2)
    np.testing.assert_allclose(g.a, [0.1, 0.11, 0.12])
    js = tmp_path / "g.json"
    js.write_text(json.dumps(g.to_dict_mm()))
    np.testing.assert_allclose(load_grid(js).r, g.r)
    assert resolve_grid("table3") is TABLE3 and resolve_grid(str(toml)).size == g.size


@pytest.mark.parametrize("text, match", [
    ("a = [100]\nb = [100]\nd = [10]\nr = [50]\npv0 = [20]\n", "missing parameter.*z"),
    ("a = [100]\nb = [100]\nd = [10]\nr = [50]\npv0 = [20]\nz = [1]\nq = [2]\n",
     "unknown grid parameter 'q'"),
    ("a = {min = 1, max = 5}\nb = [100]\nd = [10]\nr = [50]\npv0 = [20]\nz = [1]\n",
     "parameter a: a range needs exactly min, max, step"),
    ("a = {min = 1, max = 5, step = 0}\nb = [100]\nd = [10]\nr = [50]\npv0 = [20]\nz = [1]\n",
     "parameter a: step must be positive"),
    ("a = [100]\nb = [-100]\nd = [10]\nr = [50]\npv0 = [20]\nz = [1]\n",
     "parameter b must be positive"),
    ("a = [100]\nb = ['x']\nd = [10]\nr = [50]\npv0 = [20]\nz = [1]\n", "'x' is not a number"),
    ("a = [120, 100]\nb = [100]\nd = [10]\nr = [50]\npv0 = [20]\nz = [1]\n",
     "strictly increasing"),
    ("a = [100\n", "not valid TOML"),
])
def test_bad_grid_files(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(GridFormatError, match=match):
        load_grid(p)


def test_bad_grid_specs(tmp_path):
    with pytest.raises(GridFormatError, match="neither a grid preset"):
        resolve_grid("table9")
    (tmp_path / "g.yaml").write_text("a: 1")
    with pytest.raises(GridFormatError, match="unknown grid format"):
        load_grid(tmp_path / "g.yaml")
    (tmp_path / "g.json").write_text("[1, 2]")
    with pytest.raises(GridFormatError, match="top level"):
        load_grid(tmp_path / "g.json")


def test_refinement_rule_reproduces_table3_around_the_thesis_winner():
    winner = {"a": 0.140, "b": 0.140, "d": 0.030, "r": 0.090, "pv0": 0.050, "z": 0.100}
    g = refine_grid(TABLE2, winner)
    for n in ("a", "b", "r", "pv0"):
        np.testing.assert_allclose(getattr(g, n), getattr(TABLE3, n), atol=1e-12)


def test_faithful_selection_is_the_first_maximum_in_loop_order(cloud):
    grid = Grid.from_ranges_mm("s", a=[100, 140], b=[120, 140], d=[20, 30], r=[60, 90],
                               pv0=[30, 50], z=[100, 150])
    res = grid_search(BASE, grid, cloud)
    # Algorithm 1 lines 16-19 as a literal loop over the same numbers.
    best, best_k = -np.inf, -1
    for k, (mw, n) in enumerate(zip(res.mean_w.ravel(), res.reached.ravel(), strict=True)):
        if n > 0 and mw > best:
            best, best_k = mw, k
    assert res.best_index() == best_k
    p = res.params()
    assert (p.a, p.b, p.d, p.r, p.pv0) == tuple(res.point()[n] for n in ("a", "b", "d", "r",
                                                                          "pv0"))
    assert (p.c, p.s, p.phi, p.theta1_range) == (BASE.c, BASE.s, BASE.phi, BASE.theta1_range)


def test_result_save_load_and_winner_file(tmp_path, cloud):
    res = grid_search(BASE, TABLE3, cloud, mode="wellposed", coverage=0.5)
    back = SearchResult.load(res.save(tmp_path / "r.npz"))
    for n in ("reached", "mean_w", "good", "mean_inv_cond", "min_abs_det"):
        np.testing.assert_array_equal(getattr(back, n), getattr(res, n))
    assert back.best_index() == res.best_index()
    path = res.params().save(tmp_path / "w.toml")
    assert FalconParams.load(path) == res.params()
    from falcon_twin.model import compile_model

    model = compile_model(FalconParams.load(path))  # the MJCF generator accepts the winner
    assert model.neq > 0


def test_wellposed_selection_respects_coverage_and_margin(cloud):
    res = grid_search(BASE, TABLE3, cloud, mode="wellposed", coverage=0.8, det_margin=0.05)
    k = res.best_index()
    idx = np.unravel_index(k, res.grid.shape)
    assert res.good[idx] >= 0.8 * len(cloud)
    assert np.all(res.good <= res.reached)
    feasible = res.good >= res.min_good
    assert res.mean_inv_cond[idx] == np.nanmax(np.where(feasible, res.mean_inv_cond, np.nan))
    # The faithful rule on the same arrays may pick another, near-singular set (ERRATA).
    kf = res.best_index("faithful")
    assert res.mean_w.ravel()[kf] >= res.mean_w.ravel()[k]
    strict = grid_search(BASE, TABLE3, cloud, mode="wellposed", coverage=1.0, det_margin=0.9)
    with pytest.raises(RuntimeError, match="lower the coverage"):
        strict.best_index()


def test_wellposed_polish_improves_on_its_grid_starts(cloud):
    """The polish falls back to its start when differential evolution ends worse, so "never
    worse than the start" holds by construction; asserted instead: here it really improves
    on both starts (measured mean 1/cond 0.6735 -> 0.6765 and 0.6714 -> 0.6727) and moves
    off the grid point, inside the grid's range."""
    from falcon_twin.optimize.wellposed import wellposed_optimize

    grid = Grid.from_ranges_mm("s", a=[120, 140], b=[140, 180], d=[20, 30], r=[70, 90],
                               pv0=[40, 60], z=[100, 150])
    wp = wellposed_optimize(BASE, cloud, grid, coverage=0.9, top_k=2, maxiter=8, popsize=5)
    assert len(wp.polished) == 2
    for p in wp.polished:
        assert p.details.good >= 0.9 * len(cloud)
        assert p.details.mean_inv_cond > p.start_details.mean_inv_cond
        assert p.x != p.start
        for n, (lo, hi) in zip("abdr", [(0.12, 0.14), (0.14, 0.18), (0.02, 0.03),
                                        (0.07, 0.09)], strict=True):
            assert lo - 1e-12 <= p.x[n] <= hi + 1e-12  # inside the grid's range
    d = cost_details(wp.params(), cloud, wp.z)
    assert d.mean_inv_cond == pytest.approx(wp.best.details.mean_inv_cond, rel=1e-12)


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_results(cloud):
    from falcon_twin.optimize.distributed import local_cluster

    grid = TABLE3
    local = grid_search(BASE, grid, cloud, mode="wellposed", coverage=0.5, chunk=40)
    cluster, client = local_cluster(n_workers=2)
    try:
        remote = grid_search(BASE, grid, cloud, mode="wellposed", coverage=0.5, chunk=40,
                             client=client)
        assert len(client.scheduler_info()["workers"]) == 2
    finally:
        client.close()
        cluster.close()
    for n in ("reached", "mean_w", "good", "mean_w_good", "mean_inv_cond", "min_abs_det"):
        np.testing.assert_array_equal(getattr(remote, n), getattr(local, n), err_msg=n)


def test_connect_to_a_missing_scheduler_is_a_connection_error():
    from falcon_twin.optimize.distributed import connect

    with pytest.raises(ConnectionError, match="tcp://127.0.0.1:1"):
        connect("tcp://127.0.0.1:1", timeout=1.0)


def test_cli_optimize_and_cloud(tmp_path, capsys):
    from falcon_twin.cli import main

    grid = tmp_path / "g.toml"
    grid.write_text("a = [130, 140]\nb = [140]\nd = [30]\nr = [90]\npv0 = [50]\nz = [100, 150]\n")
    cloud = tmp_path / "c.npz"
    assert main(["cloud", "generate", str(cloud), "--poses", "600", "--patients", "3"]) == 0
    out = tmp_path / "o"
    assert main(["optimize", "--grid", str(grid), "--cloud", str(cloud), "--out", str(out),
                 "--coverage", "50", "--top-k", "1", "--maxiter", "3", "--quiet",
                 "--no-workspace", "--refine", "1"]) == 0
    text = capsys.readouterr().out
    assert "SYNTHETIC" in text and "faithful winner" in text and "well-posed polished" in text
    # faithful: no joint ranges (Algorithm 1 as stated); well-posed: within them; two passes
    assert "grid pass (faithful, joint ranges off)" in text
    assert "grid pass (wellposed, joint ranges on)" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["joint_limits"] == {"faithful": False, "wellposed": True}
    w = FalconParams.load(out / "faithful_winner.toml")
    assert w.b == pytest.approx(0.140)
    FalconParams.load(out / "wellposed_winner.toml")
    report = strict_json.load(out / "report.json")
    assert [d["label"] for d in report["designs"]][1:] == ["thesis optimum", "faithful winner",
                                                          "well-posed winner"]
    assert (out / "fig10_g_faithful.png").stat().st_size > 0
    index = (out / "index.html").read_text()
    assert '<img src="fig10_g_faithful.png"' in index and "thesis optimum" in index
    assert main(["cloud", "plot", "--cloud", str(cloud), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "cloud.png").stat().st_size > 0
    assert main(["optimize", "--grid", "nogrid", "--quiet"]) == 2
    assert "neither a grid preset" in capsys.readouterr().err


def test_report_rows_compare_designs(tmp_path, cloud):
    from falcon_twin.optimize.report import (
        THESIS_OPTIMUM_Z,
        design_row,
        format_rows,
        thesis_optimum,
        write_report,
    )

    opt = thesis_optimum(BASE)
    assert (opt.a, opt.b, opt.d, opt.r, opt.pv0) == (0.14, 0.14, 0.03, 0.09, 0.05)
    # (THESIS_OPTIMUM_Z, ERRATA E10: the published reach of the optimum at it is checked in
    # tests/test_published_figures.py)
    row = design_row("thesis", opt, THESIS_OPTIMUM_Z, cloud)
    d = cost_details(opt, cloud, 0.1)
    assert row["reached"] == d.reached and row["good"] == d.good
    assert row["min_abs_det_Ar"] == d.min_abs_det
    ext = row["workspace_extents_mm"]
    assert ext["z"][0] > 0 and ext["x"][0] < 0 < ext["x"][1]
    assert row["workspace_volume_L"] > 1.0
    text = format_rows([row])
    assert "reached, in ranges" in text and "workspace z [mm]" in text
    assert "reached, no ranges" in text
    f = cost_details(opt, cloud, 0.1, wellposed=False, joint_limits=False)
    assert row["reached_no_limits"] == f.reached >= row["reached"]
    path = write_report([row], tmp_path / "r.json", header="SYNTHETIC")
    assert json.loads(path.read_text())["designs"][0]["label"] == "thesis"
    assert path.with_suffix(".txt").read_text().startswith("SYNTHETIC")

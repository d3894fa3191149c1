"""Algorithm 1, faithful: the kernel against an independent implementation written from the
thesis (tests/algorithm1_independent.py) on the thesis's grids, Tables 2 and 3.

Counts must be equal. Costs (mean eq 44 over the reached points) must agree to 1e-9
relative, except for a set whose cost float64 cannot fix to 1e-9: rounding moves a point's
``w`` by about ``eps / |det A_r|`` of itself in any implementation, so a set gets the extra
allowance ``10 eps sum(w / |det A_r|) / sum(w)`` (its conditioning, computed by the independent
implementation). On the full Table 2 (SYNTHETIC cloud) that allowance matters for 14 of
196,020 sets, all dominated by a point within |det A_r| < 2e-7 of a parallel singularity.
"""

from __future__ import annotations

import argparse

import algorithm1_independent as independent
import numpy as np
import pytest

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize import TABLE2, TABLE3, cost, grid_search
from falcon_twin.optimize.kernel import evaluate_designs
from falcon_twin.params import FalconParams

BASE = FalconParams.preset("original")
EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def cloud():
    return default_cloud_xyz()


def _designs(grid):
    return grid.points().reshape(-1, grid.z.size, 6)[:, 0, :5]


def _check(reached, mean_w, ind, *, rtol=1e-9):
    """Kernel ``reached``/``mean_w`` ``(n, n_z)`` against the independent sums."""
    r, sw, sc = ind
    np.testing.assert_array_equal(reached, r)
    hit = r > 0
    assert np.all(np.isnan(mean_w[~hit]))
    want = sw[hit] / r[hit]
    rel = np.abs(mean_w[hit] - want) / want
    allowance = rtol + 10 * EPS * sc[hit] / sw[hit]
    bad = np.flatnonzero(rel > allowance)
    assert bad.size == 0, (rel[bad][:5], allowance[bad][:5])
    return rel, allowance


def test_plain_python_and_compiled_independent_agree(cloud):
    designs = _designs(TABLE3)[::97]
    for limits in (False, True):
        plain = independent.evaluate(BASE, cloud[::40], designs, TABLE3.z,
                                     joint_limits=limits, fast=False)
        fast = independent.evaluate(BASE, cloud[::40], designs, TABLE3.z,
                                    joint_limits=limits)
        for p, f in zip(plain, fast, strict=True):
            np.testing.assert_array_equal(p, f)
        assert plain[0].max() > 0


@pytest.mark.parametrize("limits", [False, True])
def test_table3_equals_the_independent_algorithm1(cloud, limits):
    # The whole Table 3 grid (648 sets) on the whole cloud.
    res = grid_search(BASE, TABLE3, cloud, joint_limits=limits)
    assert res.joint_limits is limits
    ind = independent.evaluate(BASE, cloud, _designs(TABLE3), TABLE3.z, joint_limits=limits)
    rel, allowance = _check(res.reached.reshape(-1, TABLE3.z.size),
                            res.mean_w.reshape(-1, TABLE3.z.size), ind)
    assert rel.max() <= 1e-9  # Table 3 needs no allowance
    assert 0 < ind[0].min() < ind[0].max() <= len(cloud)


@pytest.mark.parametrize("limits", [False, True])
def test_a_table2_sample_equals_the_independent_algorithm1(cloud, limits):
    rng = np.random.default_rng(15)
    designs = _designs(TABLE2)[rng.choice(TABLE2.size // TABLE2.z.size, 300, replace=False)]
    out = evaluate_designs(BASE, cloud, designs, TABLE2.z, joint_limits=limits)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_w = np.where(out.reached > 0, out.sum_w / out.reached, np.nan)
    ind = independent.evaluate(BASE, cloud, designs, TABLE2.z, joint_limits=limits)
    _check(out.reached, mean_w, ind)
    assert (ind[0] == 0).any() and (ind[0] > 0).any()


@pytest.mark.parametrize("limits", [False, True])
def test_random_designs_of_a_wide_box_equal_the_independent_algorithm1(cloud, limits):
    # The kernel's early exits (th3, the band of p_w^2 per a) off the thesis's grids too:
    # lengths from 5 to 400 mm, shifts from -100 to 500 mm, the cloud's spread scaled up.
    rng = np.random.default_rng(7)
    lo = np.array([5, 20, 1, 5, 0]) * 1e-3
    hi = np.array([200, 400, 50, 200, 150]) * 1e-3
    designs = lo + (hi - lo) * rng.random((400, 5))
    zs = np.array([-0.1, 0.0, 0.05, 0.12, 0.2, 0.5])
    xyz = cloud[::5] * 2.0
    out = evaluate_designs(BASE, xyz, designs, zs, joint_limits=limits)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_w = np.where(out.reached > 0, out.sum_w / out.reached, np.nan)
    ind = independent.evaluate(BASE, xyz, designs, zs, joint_limits=limits)
    _check(out.reached, mean_w, ind)
    assert 0.05 < np.mean(ind[0] > 0) < 0.95


def test_faithful_mode_ignores_the_joint_ranges_and_the_option_restores_them(cloud):
    # The thesis states no joint ranges: faithful counts are what the inverse model reaches.
    p = FalconParams.preset("optimized")
    grid = TABLE3.subgrid(a=slice(0, 1), b=slice(1, 2))
    free = grid_search(p, grid, cloud)
    limited = grid_search(p, grid, cloud, joint_limits=True)
    assert free.joint_limits is False and limited.joint_limits is True
    assert np.all(free.reached >= limited.reached) and np.any(free.reached > limited.reached)
    wp = grid_search(p, grid, cloud, mode="wellposed")
    assert wp.joint_limits is True
    np.testing.assert_array_equal(wp.reached, limited.reached)
    # cost() is Algorithm 1's cost: no ranges unless asked for
    w, n = cost(p, cloud, 0.1)
    wl, nl = cost(p, cloud, 0.1, joint_limits=True)
    ind = independent.evaluate(p, cloud, [[p.a, p.b, p.d, p.r, p.pv0]], [0.1])
    ind_l = independent.evaluate(p, cloud, [[p.a, p.b, p.d, p.r, p.pv0]], [0.1],
                                 joint_limits=True)
    assert (n, nl) == (ind[0][0, 0], ind_l[0][0, 0]) and n > nl
    assert w == pytest.approx(ind[1][0, 0] / n, rel=1e-9)
    assert wl == pytest.approx(ind_l[1][0, 0] / nl, rel=1e-9)


def test_search_result_file_keeps_the_joint_limit_setting(cloud, tmp_path):
    from falcon_twin.optimize import SearchResult

    grid = TABLE3.subgrid(a=slice(0, 1), b=slice(0, 1), d=slice(0, 1))
    for limits in (False, True):
        res = grid_search(BASE, grid, cloud[::20], joint_limits=limits)
        back = SearchResult.load(res.save(tmp_path / f"r{limits}.npz"))
        assert back.joint_limits is limits
        np.testing.assert_array_equal(back.reached, res.reached)


def test_cli_joint_limits_option():
    from falcon_twin.cli import optimize as cli

    ap = argparse.ArgumentParser()
    cli.register(ap.add_subparsers(dest="cmd"))
    assert ap.parse_args(["optimize"]).joint_limits is None  # per mode: off faithful, on wp
    assert ap.parse_args(["optimize", "--joint-limits"]).joint_limits is True
    assert ap.parse_args(["optimize", "--no-joint-limits"]).joint_limits is False


@pytest.fixture(scope="module")
def table2(cloud):
    """The full Table 2 in faithful mode (no joint ranges): 196,020 sets x 10,954 points,
    about a minute on 2 cores (the slow tests below share it)."""
    return grid_search(BASE, TABLE2, cloud)


@pytest.mark.slow
@pytest.mark.timeout(1200)  # 150-205 s measured at load 8-10; the default is 600 s
def test_full_table2_equals_the_independent_algorithm1(cloud, table2):
    res = table2
    ind = independent.evaluate(BASE, cloud, _designs(TABLE2), TABLE2.z)
    rel, allowance = _check(res.reached.reshape(-1, TABLE2.z.size),
                            res.mean_w.reshape(-1, TABLE2.z.size), ind)
    assert np.count_nonzero(rel > 1e-9) <= 30  # 14 measured (up to 2.1e-8), near a singularity
    assert np.median(rel) < 1e-13


@pytest.mark.slow
def test_faithful_winner_is_the_published_one(cloud, table2):
    """docs/optimisation.md's faithful winner (``falcon-twin optimize``'s defaults: Table 2,
    one refinement step around the winner, the better stage wins) from the Table 2 pass
    above and the refinement grid (729 sets): its lengths and z to the printed 0.1 mm, its
    mean eq 44 to the printed digits (the column's other figures:
    tests/test_published_figures.py)."""
    from test_published_figures import optimize_report

    from falcon_twin.optimize import refine_grid

    refined = grid_search(BASE, refine_grid(TABLE2, TABLE2.point(table2.best_index())), cloud)
    best = max((table2, refined), key=lambda s: float(s.mean_w.ravel()[s.best_index()]))
    point = best.grid.point(best.best_index())
    pub = optimize_report()["faithful winner"]
    for name in ("a", "b", "d", "r", "pv0", "z"):
        assert point[name] * 1e3 == pytest.approx(float(pub[f"{name} [mm]"]), abs=0.05), name
    assert format(float(best.mean_w.ravel()[best.best_index()]), ".4g") == pub[
        "mean w, no ranges"]

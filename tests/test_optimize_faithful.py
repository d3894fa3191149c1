"""Algorithm 1, faithful: the kernel against an independent implementation written from the
thesis (tests/algorithm1_independent.py) on the thesis's grids, Tables 2 and 3.

Counts must be equal. Costs (mean eq 44 over the reached points) must agree to 1e-9
relative. Near a parallel singularity float64 cannot fix a cost to 1e-9 in any
implementation (rounding moves a point's ``w`` by about ``eps / |det A_r|`` of itself), so
both recompute the points that dominate a set's rounding error in extended precision, each
in its own way: the kernel runs its own leg formulas on mpmath numbers
(:mod:`falcon_twin.optimize.extended`), the independent implementation its own steps
(:func:`algorithm1_independent.point_w_extended`). Without that, 14 of Table 2's 196,020
sets differed by up to 2.1e-8, each dominated by a point within |det A_r| < 2e-7 of the
singularity.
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
#: the independent implementation's own refinement threshold (the kernel's: REFINE_TOL)
IND_TOL = 1e-11


def _independent(params, xyz, designs, zs, **kw):
    return independent.evaluate(params, xyz, designs, zs, refine_tol=IND_TOL, **kw)


@pytest.fixture(scope="module")
def cloud():
    return default_cloud_xyz()


def _designs(grid):
    return grid.points().reshape(-1, grid.z.size, 6)[:, 0, :5]


def _check(reached, mean_w, ind, *, rtol=1e-9):
    """Kernel ``reached``/``mean_w`` ``(n, n_z)`` against the independent sums; returns the
    relative cost differences of the reached sets."""
    r, sw, sc = ind
    np.testing.assert_array_equal(reached, r)
    hit = r > 0
    assert np.all(np.isnan(mean_w[~hit]))
    assert np.all(EPS * sc[hit] <= IND_TOL * sw[hit])  # the refinement did its job
    want = sw[hit] / r[hit]
    rel = np.abs(mean_w[hit] - want) / want
    bad = np.flatnonzero(rel > rtol)
    assert bad.size == 0, rel[bad][:5]
    return rel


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
    ind = _independent(BASE, cloud, _designs(TABLE3), TABLE3.z, joint_limits=limits)
    _check(res.reached.reshape(-1, TABLE3.z.size), res.mean_w.reshape(-1, TABLE3.z.size), ind)
    assert 0 < ind[0].min() < ind[0].max() <= len(cloud)


@pytest.mark.parametrize("limits", [False, True])
def test_a_table2_sample_equals_the_independent_algorithm1(cloud, limits):
    rng = np.random.default_rng(15)
    designs = _designs(TABLE2)[rng.choice(TABLE2.size // TABLE2.z.size, 300, replace=False)]
    out = evaluate_designs(BASE, cloud, designs, TABLE2.z, joint_limits=limits)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_w = np.where(out.reached > 0, out.sum_w / out.reached, np.nan)
    ind = _independent(BASE, cloud, designs, TABLE2.z, joint_limits=limits)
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
    ind = _independent(BASE, xyz, designs, zs, joint_limits=limits)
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
    ind = _independent(p, cloud, [[p.a, p.b, p.d, p.r, p.pv0]], [0.1])
    ind_l = _independent(p, cloud, [[p.a, p.b, p.d, p.r, p.pv0]], [0.1], joint_limits=True)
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


#: Table 2's worst-conditioned set (design [a, b, d, r, pv0] and z, metres): float64 alone
#: leaves eps sum(w / |det A_r|) / sum(w) = 5.1e-8 on it (found by a full Table 2 run)
NEAR_SINGULAR = (np.array([150.0, 140.0, 30.0, 140.0, 20.0]) * 1e-3, 0.1)


def _points(design, z, xyz):
    """The independent per-point ``w`` and ``w / |det A_r|`` of one set, float64."""
    r, sw, sc = (np.zeros((1, 1), np.int64), np.zeros((1, 1)), np.zeros((1, 1)))
    pw, pc = np.zeros((1, 1, len(xyz))), np.zeros((1, 1, len(xyz)))
    independent.algorithm1_sums_fast(
        *(np.ascontiguousarray(xyz[:, i]) for i in range(3)), np.array([design]),
        np.array([z]), float(BASE.c), float(BASE.s), np.asarray(BASE.phi, float), False,
        np.zeros((3, 2)), r, sw, sc, pw, pc)
    return pw[0, 0], pc[0, 0]


def test_near_singular_points_in_extended_precision_agree(cloud):
    # The kernel's extended path (its own leg formulas on mpmath numbers) and the
    # independent one (its own steps on mpmath numbers) give the same float64 number at the
    # set's worst points, where their float64 values differ in the 8th digit.
    from falcon_twin.optimize import extended

    design, z = NEAR_SINGULAR
    w, cond = _points(design, z, cloud)
    worst = np.argsort(-cond)[:12]
    ours = extended.eq44(design, z, cloud[worst], BASE.c, BASE.s, BASE.phi)
    theirs = independent.point_w_extended(BASE, design, z, cloud[worst])
    np.testing.assert_allclose(ours, theirs, rtol=4 * EPS, atol=0)
    assert np.max(np.abs(w[worst[0]] - theirs[0]) / theirs[0]) > 1e-9  # float64 is off


def test_a_near_singular_set_is_recomputed_to_its_exact_cost(cloud):
    # On a subsample of the cloud that keeps the set's dominant point: the exact cost (every
    # point in extended precision) against the kernel, which recomputes only the points
    # that dominate the rounding error.
    from falcon_twin.optimize.kernel import REFINE_TOL

    design, z = NEAR_SINGULAR
    _, cond = _points(design, z, cloud)
    xyz = cloud[np.union1d(np.arange(0, len(cloud), 25), np.argsort(-cond)[:3])]
    w, _ = _points(design, z, xyz)
    hit = w > 0
    exact = independent.point_w_extended(BASE, design, z, xyz[hit]).sum() / hit.sum()
    out = evaluate_designs(BASE, xyz, [design], [z], joint_limits=False)
    assert out.reached[0, 0] == hit.sum()
    assert EPS * out.sum_w_cond[0, 0] <= REFINE_TOL * out.sum_w[0, 0]
    assert out.sum_w[0, 0] / out.reached[0, 0] == pytest.approx(exact, rel=1e-10)
    assert abs(w.sum() / hit.sum() - exact) > 1e-9 * exact  # float64 alone would miss it


@pytest.fixture(scope="module")
def table2(cloud):
    """The full Table 2 in faithful mode (no joint ranges): 196,020 sets x 10,954 points,
    about a minute on 2 cores (the slow tests below share it)."""
    return grid_search(BASE, TABLE2, cloud)


@pytest.mark.slow
@pytest.mark.timeout(1200)  # 150-205 s measured at load 8-10; the default is 600 s
def test_full_table2_equals_the_independent_algorithm1(cloud, table2):
    res = table2
    ind = _independent(BASE, cloud, _designs(TABLE2), TABLE2.z)
    rel = _check(res.reached.reshape(-1, TABLE2.z.size), res.mean_w.reshape(-1, TABLE2.z.size),
                 ind)
    assert rel.max() <= 2e-10  # docs/optimisation.md: 1.1e-10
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

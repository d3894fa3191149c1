"""The fast kernel against the numpy reference (on falcon_twin.kinematics) and an independent
slow loop; the Algorithm 1 line-9 regression (ERRATA E12)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize import TABLE2, TABLE3, Grid, cost, cost_details, grid_search
from falcon_twin.optimize.kernel import evaluate_designs, mode_signs
from falcon_twin.optimize.reference import (
    design_params,
    reference_mode_sign,
    reference_terms,
    reference_w,
)
from falcon_twin.params import FalconParams

BASE = FalconParams.preset("original")


@pytest.fixture(scope="module")
def cloud():
    return default_cloud_xyz()


def _designs(grid):
    return grid.points().reshape(-1, grid.z.size, 6)[:, 0, :5]


def _compare(base, xyz, designs, zs, *, rtol=1e-9):
    out = evaluate_designs(base, xyz, designs, zs, wellposed=True)
    modes = mode_signs(base, designs)
    for i, dsg in enumerate(designs):
        p = design_params(base, *dsg)
        assert modes[i] == reference_mode_sign(p)
        for iz, z in enumerate(zs):
            ref = reference_terms(p, xyz, z, mode_sign=modes[i])
            assert out.reached[i, iz] == ref.reached, (dsg, z)
            assert out.good[i, iz] == ref.good, (dsg, z)
            for got, want in ((out.sum_w[i, iz], ref.sum_w),
                              (out.sum_w_good[i, iz], ref.sum_w_good),
                              (out.sum_inv_cond[i, iz], ref.sum_inv_cond)):
                assert got == pytest.approx(want, rel=rtol, abs=1e-300), (dsg, z)
            if ref.reached:
                assert out.min_abs_det[i, iz] == pytest.approx(ref.min_abs_det, rel=rtol)
    return out


def test_kernel_matches_reference_on_table3(cloud):
    xyz = cloud[::6]
    out = _compare(BASE, xyz, _designs(TABLE3)[::2], TABLE3.z)
    assert out.reached.min() < out.reached.max()  # the grid exercises both outcomes
    assert np.any(out.good < out.reached)


def test_kernel_matches_reference_on_a_table2_sample(cloud):
    rng = np.random.default_rng(0)
    designs = _designs(TABLE2)[rng.choice(32670, 60, replace=False)]
    out = _compare(BASE, cloud[::4], designs, TABLE2.z)
    assert (out.reached == 0).any() and (out.reached > 0).any()


@pytest.mark.parametrize("preset", ["novint", "optimized"])
def test_kernel_matches_reference_for_other_limits(cloud, preset):
    base = FalconParams.preset(preset)
    designs = _designs(TABLE3)[::9]
    _compare(base, cloud[::5], designs, [0.05, 0.1, 0.15])


def test_reference_w_equals_kinematics_manipulability(cloud):
    # |det J| (used by the reference) against kinematics.manipulability's sqrt(det(J J^T)).
    for dsg in _designs(TABLE3)[::50]:
        p = design_params(BASE, *dsg)
        mask, w_det, w_man = reference_w(p, cloud[::7] + [0, 0, 0.1])
        assert mask.any()
        np.testing.assert_allclose(w_det, w_man, rtol=1e-6)


def _slow_reached(p: FalconParams, xyz, z) -> int:
    """An independent implementation: the thesis's quadratic in tan(th1/2) (eqs 10-12 with
    ERRATA E1, '-' root of E3), eq 13 with atan2 (E2), plain Python floats."""
    count = 0
    for x, y, zz in xyz:
        pz = zz + z
        ok = True
        for phi in p.phi:
            pu = math.cos(phi) * x + math.sin(phi) * y - p.r  # eq 8
            pv = -math.sin(phi) * x + math.cos(phi) * y + p.pv0
            pw = pz
            arg = (pv - p.s) / p.b
            if abs(arg) > 1:
                ok = False
                break
            th3 = math.acos(arg)  # eq 9
            K = 2 * p.d + p.b * math.sin(th3)
            l0 = pw**2 + pu**2 + 2 * p.c * pu - K**2 - 2 * p.a * pu + (p.a - p.c) ** 2  # eq 11
            l1 = -4 * p.a * pw
            l2 = pw**2 + pu**2 + 2 * p.c * pu - K**2 + 2 * p.a * pu + (p.a + p.c) ** 2  # E1
            disc = l1**2 - 4 * l2 * l0
            if disc < 0 or l2 == 0:
                ok = False
                break
            t1 = (-l1 - math.sqrt(disc)) / (2 * l2)  # eq 12
            th1 = 2 * math.atan(t1)
            th2 = math.atan2(pw - p.a * math.sin(th1), pu + p.c - p.a * math.cos(th1))  # E2
            rel = (th2 - th1 + math.pi) % (2 * math.pi) - math.pi
            if not (p.theta1_range[0] <= th1 <= p.theta1_range[1]
                    and p.theta2_rel_range[0] <= rel <= p.theta2_rel_range[1]
                    and p.theta3_range[0] <= th3 <= p.theta3_range[1]):
                ok = False
                break
        count += ok
    return count


def test_counts_against_an_independent_slow_loop(cloud):
    grid = Grid.from_ranges_mm("small", a=[100, 140], b=[120, 140], d=[20, 30], r=[60, 90],
                               pv0=[30, 50], z=[100, 150])
    xyz = cloud[::60]
    res = grid_search(BASE, grid, xyz, joint_limits=True)  # the slow loop tests the ranges
    pts = grid.points()
    for k in range(0, grid.size, 3):
        a, b, d, r, pv0, z = pts[k]
        p = design_params(BASE, a, b, d, r, pv0)
        assert res.reached.ravel()[k] == _slow_reached(p, xyz, z), pts[k]
    assert 0 < res.reached.min() and res.reached.max() <= len(xyz)


def test_line9_regression_shift_a_copy(cloud):
    """Algorithm 1 line 9 as printed shifts the cloud in place, so z accumulates (E12)."""
    p = FalconParams.preset("optimized")
    xyz = cloud.copy()
    before = xyz.copy()
    zs = [0.1, 0.2, 0.3]
    fresh = [cost(p, xyz, z) for z in zs]
    np.testing.assert_array_equal(xyz, before)  # the caller's cloud is untouched
    # The grid search's z slices are the same as fresh evaluations at each z.
    grid = Grid(a=[p.a], b=[p.b], d=[p.d], r=[p.r], pv0=[p.pv0], z=zs)
    res = grid_search(p, grid, xyz)
    assert res.reached.ravel().tolist() == [n for _, n in fresh]
    np.testing.assert_allclose(res.mean_w.ravel(), [w for w, _ in fresh], rtol=1e-15)
    # The printed algorithm: p_z = p_z + z inside the z loop -> z = 0.1, 0.3, 0.6 in effect.
    buggy, pts = [], cloud.copy()
    for z in zs:
        pts[:, 2] += z
        buggy.append(cost(p, pts, 0.0))
    assert buggy[0] == fresh[0]
    assert buggy[1][1] != fresh[1][1]
    w3, n3 = cost(p, cloud, 0.3)
    assert buggy[1][1] == n3 and buggy[1][0] == pytest.approx(w3, rel=1e-12)


def test_cost_values_and_details(cloud):
    p = FalconParams.preset("optimized")
    w, n = cost(p, cloud, 0.1)  # faithful: no joint ranges
    ref = reference_terms(p, cloud, 0.1, joint_limits=False)
    assert n == ref.reached and w == pytest.approx(ref.sum_w / ref.reached, rel=1e-12)
    d = cost_details(p, cloud, 0.1)
    assert d.n_points == len(cloud) and d.good <= d.reached
    assert 0 < d.mean_inv_cond <= 1
    w0, n0 = cost(p, cloud, 5.0)  # far away: nothing reached
    assert n0 == 0 and math.isnan(w0)


def test_bad_inputs_give_clear_errors(cloud):
    p = FalconParams.preset("optimized")
    with pytest.raises(ValueError, match=r"cloud_xyz must have shape \(N, 3\)"):
        cost(p, cloud[:, :2], 0.1)
    bad = cloud[:5].copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="cloud_xyz row 3 is not finite"):
        cost(p, bad, 0.1)
    with pytest.raises(ValueError, match="theta1_range.*inside \\[-180, 180\\]"):
        cost(p.replace(theta1_range=(-4.0, 1.0)), cloud, 0.1, joint_limits=True)
    with pytest.raises(ValueError, match="design a must be positive"):
        evaluate_designs(p, cloud, [[-0.1, 0.1, 0.01, 0.05, 0.02]], [0.1])
    with pytest.raises(ValueError, match="zs must be"):
        evaluate_designs(p, cloud, [[0.1, 0.1, 0.01, 0.05, 0.02]], [np.inf])


def test_working_mode_of_the_presets_is_negative_and_matches_the_workspace_module():
    from falcon_twin import kinematics, workspace

    for name in ("original", "novint", "optimized"):
        p = FalconParams.preset(name)
        sign = mode_signs(p, [[p.a, p.b, p.d, p.r, p.pv0]])[0]
        home = workspace.home_position(p)
        assert sign == -1.0 == np.sign(kinematics.det_Ar(p, home)), name

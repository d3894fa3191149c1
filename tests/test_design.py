"""The designer (falcon_twin.optimize.design): kernels against the numpy models, the rules,
files, the front, the pick and the verdict."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from falcon_twin import dynamics, kinematics, workspace
from falcon_twin.data import default_cloud_xyz
from falcon_twin.optimize.design import (
    Designer,
    DesignSpaceError,
    Settings,
    load_space,
    pack_params,
    pick_knee,
    point_maps,
    run_nsga2,
    torque_verdict,
)
from falcon_twin.optimize.design.evaluate import METRICS, evaluate_packed
from falcon_twin.optimize.design.problem import non_dominated
from falcon_twin.optimize.kernel import kernel_constants
from falcon_twin.params import FalconParams

G = (0.0, 0.0, -9.81)


@pytest.fixture(scope="module")
def cloud():
    return default_cloud_xyz()


def _reference(params, xyz, tau, f_target, det_margin=0.05):
    """Per-point figures from falcon_twin.kinematics / dynamics (numpy)."""
    good = workspace.usable(params, xyz, z_min=-np.inf, det_margin=det_margin)
    J = kinematics.jacobian(params, xyz=xyz[good])
    Gt = dynamics.gravity(params, xyz=xyz[good], gravity=G)
    col = np.linalg.norm(J, axis=-2)
    force = ((tau - np.abs(Gt)) / col).min(-1)
    torque = (f_target * col + np.abs(Gt)).max(-1)
    return good, J, Gt, force, torque, col.max(-1), 1.0 / kinematics.condition_number(J)


@pytest.mark.parametrize("name,z", [("optimized", 0.14), ("original", 0.10), ("novint", 0.12)])
def test_point_maps_match_numpy_models(cloud, name, z):
    p = FalconParams.preset(name)
    xyz = cloud + [0.0, 0.0, z]
    tau = p.max_joint_torque
    maps = point_maps(cloud, pack_params(p, z, probe=False), det_margin=0.05, gravity=G,
                      tau_max=tau, f_target=4.0)
    good, J, Gt, force, torque, step, ic = _reference(p, xyz, tau, 4.0)
    assert good.sum() > 1000
    np.testing.assert_array_equal(maps.good, good)
    np.testing.assert_allclose(maps.force[good], force, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(maps.torque[good], torque, rtol=1e-9)
    np.testing.assert_allclose(maps.step[good], step, rtol=1e-9)
    np.testing.assert_allclose(maps.inv_cond[good], ic, rtol=1e-7)
    det = kinematics.det_Ar(p, xyz)
    within = kinematics.inverse(p, xyz).within_limits
    np.testing.assert_array_equal(maps.within, within)
    np.testing.assert_allclose(maps.det[within], det[within], atol=1e-12)


def test_force_is_the_ball_inside_the_torque_box(cloud):
    # The figure is the largest force rendered in every direction: tau = J^T F + G stays in
    # the motors' box for |F| = f in any direction, and leaves it just beyond f.
    p = FalconParams.preset("optimized")
    z = 0.16
    maps = point_maps(cloud[:400], pack_params(p, z, probe=False), det_margin=0.05, gravity=G,
                      tau_max=p.max_joint_torque, f_target=4.0)
    idx = np.flatnonzero(maps.good & (maps.force > 0))[:20]
    rng = np.random.default_rng(0)
    u = rng.standard_normal((4000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for j in idx:
        x = cloud[j] + [0, 0, z]
        J = kinematics.jacobian(p, xyz=x)
        g = dynamics.gravity(p, xyz=x)
        f = maps.force[j]
        tau = (f * u) @ J + g  # tau = J^T F + G
        assert np.abs(tau).max() <= p.max_joint_torque * (1 + 1e-9)
        i = int(np.argmin((p.max_joint_torque - np.abs(g)) / np.linalg.norm(J, axis=0)))
        n = J[:, i] / np.linalg.norm(J[:, i]) * np.sign(g[i])  # towards the active face
        assert abs((1.01 * f * n) @ J[:, i] + g[i]) > p.max_joint_torque


def test_packing_follows_the_kernel_layout():
    p = FalconParams.preset("novint").replace(theta2_rel_range=(0.3, 2.5), c=0.02, s=0.03)
    P = pack_params(p, 0.1)
    consts = kernel_constants(p).consts
    np.testing.assert_allclose(P[6:16], consts[0:10], rtol=0, atol=1e-15)
    np.testing.assert_allclose(P[16:22], consts[12:18], rtol=0, atol=1e-15)


def test_rules_give_back_the_original_and_scale():
    space = load_space()
    p0 = FalconParams.preset("original")
    x = space.vector(p0, 0.1)
    x[space.names.index("knee_max")] = math.pi
    p = space.params(x)
    for name in ("theta1_range", "theta2_rel_range", "theta3_range"):
        np.testing.assert_allclose(getattr(p, name), getattr(p0, name), atol=1e-12)
    # longer crank: the fold stop opens; wider rods: the parallelogram range opens
    x2 = x.copy()
    x2[space.names.index("a")] = 0.14
    x2[space.names.index("d")] = 0.03
    p2 = space.params(x2)
    assert p2.theta2_rel_range[1] > p0.theta2_rel_range[1]
    assert p2.theta3_range[0] < p0.theta3_range[0]
    assert p2.theta1_range == p0.theta1_range  # the drive's stops do not scale
    x2[space.names.index("knee_max")] = math.radians(150)
    assert math.isclose(space.params(x2).theta2_rel_range[1], math.radians(150))
    assert math.isclose(p2.m_a, 0.140 * space.rules.density_a)


def test_saved_design_records_z(tmp_path):
    space = load_space()
    x = space.vector(FalconParams.preset("optimized"), 0.187)
    p = space.params(x, name="pick")
    path = p.save(tmp_path / "pick.toml")
    assert "mount_z = 187" in path.read_text()
    q = FalconParams.load(path)
    assert q == p and math.isclose(q.mount_z, 0.187)


def test_bounds_file_errors_name_the_variable(tmp_path):
    f = tmp_path / "b.toml"
    f.write_text("[bounds]\na = [60, 150]\nb = [100, 300]\nd = [10, 30]\nr = [50, 150]\n"
                 "pv0 = [20, 100]\nz = [100, 600]\nphi = [-20, 20]\n")
    space = load_space(f)
    assert space.names == ("a", "b", "d", "r", "pv0", "z", "phi")
    assert math.isclose(space.bounds["phi"][1], math.radians(20))
    f.write_text("[bounds]\na = [60, 150]\n")
    with pytest.raises(DesignSpaceError, match="'b'"):
        load_space(f)
    f.write_text("[bounds]\na = [3, 150]\nb = [1, 3]\nd = [10, 30]\nr = [5, 9]\npv0 = [1, 2]\n"
                 "z = [1, 2]\n")
    with pytest.raises(DesignSpaceError, match="a's low bound 3 mm"):
        load_space(f)
    f.write_text("[bounds]\nq = [1, 2]\n")
    with pytest.raises(DesignSpaceError, match="unknown variable 'q'"):
        load_space(f)


def test_hazard_counts_other_mode_samples(cloud):
    # Kernel against numpy on the same samples: configurations within the joint ranges whose
    # det A_r has the other mode's sign. The original preset (Table 1 ranges) has some near
    # the cloud's edge; the optimized preset's 150 deg knee stop leaves none.
    d = Designer(load_space(), cloud, Settings(hazard_samples=4096))
    for name, expect_hazard in (("original", True), ("optimized", False)):
        p = FalconParams.preset(name)
        row = d.evaluate_params(p, 0.1)
        pts = np.vstack([cloud, d.hazard]) + [0, 0, 0.1]
        within = kinematics.inverse(p, pts).within_limits
        det = kinematics.det_Ar(p, pts)
        sign = np.sign(kinematics.det_Ar(p, workspace.home_position(p)))
        n_bad = int(np.count_nonzero(within & (np.sign(det) != sign)))
        assert row["hazard_count"] == n_bad
        assert (n_bad > 0) == expect_hazard
        assert (row["hazard_det_min"] < 0) == expect_hazard


def test_mode_rule_is_the_workspace_rule():
    from falcon_twin.optimize.design.evaluate import mode_signs

    for name in ("original", "optimized", "novint"):
        p = FalconParams.preset(name)
        s = mode_signs(pack_params(p)[None, :])[0]
        assert s == np.sign(kinematics.det_Ar(p, workspace.home_position(p)))


def test_front_pick_and_torque_verdict(cloud):
    sub = cloud[::8]
    space = load_space()
    d = Designer(space, sub, Settings(hazard_samples=512))
    res = run_nsga2(d, n_designs=300, pop_size=30, seed=1,
                    initial=[space.vector(FalconParams.preset("original"), 0.1)])
    assert res.n_evaluated >= 300 and len(res.front) > 0
    F, Gc = d.objectives(res.archive)
    feas = Gc[:, 0] <= 0
    assert set(res.front) <= set(np.flatnonzero(feas))
    # no feasible design dominates a front member
    Ff = F[feas]
    for i in res.front:
        dom = np.all(Ff <= F[i], axis=1) & np.any(Ff < F[i], axis=1)
        assert not dom.any()
    assert len(non_dominated(F[res.front])) == len(res.front)
    front = res.table
    k, rule = pick_knee(front, coverage_min=0.5, goal={"coverage": 0.5, "force_N": 100.0,
                                                       "a_plus_b_mm": 300.0})
    assert 0 <= k < len(front) and front["coverage"][k] >= 0.5 and "covering >= 50%" in rule
    # the verdict's torque gives the target force at every covered pose of that design
    goal = {"coverage": 0.5, "force_N": 4.0, "a_plus_b_mm": 400.0}
    v = torque_verdict(front, goal)
    assert v["n_geometric"] > 0
    i = v["least_torque_index"]
    p = space.params(res.x(i))
    d2 = Designer(space, sub, Settings(tau_max=v["least_torque_Nm"], hazard_samples=64))
    row = d2.evaluate_params(p)
    assert math.isclose(row["force_min_N"], 4.0, rel_tol=1e-9)
    assert math.isclose(row["coverage"], front["coverage"][i])


def test_evaluate_packed_summary_matches_maps(cloud):
    space = load_space()
    rng = np.random.default_rng(3)
    X = space.lower + rng.random((6, len(space.names))) * (space.upper - space.lower)
    X[0] = space.vector(FalconParams.preset("optimized"), 0.15)
    d = Designer(space, cloud[::4], Settings(hazard_samples=128))
    P = d.packed(X)
    out = evaluate_packed(cloud[::4], d.hazard, P, det_margin=0.05, gravity=G,
                          tau_max=d.tau_max, f_target=4.0)
    col = {k: out[:, i] for i, k in enumerate(METRICS)}
    for k in range(len(X)):
        m = point_maps(cloud[::4], P[k], det_margin=0.05, gravity=G, tau_max=d.tau_max,
                       f_target=4.0)
        assert col["good"][k] == m.good.sum()
        if m.good.any():
            assert col["force_min"][k] == np.nanmin(m.force)
            assert col["force_median"][k] == np.median(m.force[m.good])
            assert col["inv_cond_min"][k] == np.nanmin(m.inv_cond)
        else:
            assert np.isnan(col["force_min"][k])


@pytest.mark.slow
def test_cli_design_writes_a_loadable_pick(tmp_path):
    from falcon_twin.cli import main

    out = tmp_path / "d"
    rc = main(["design", "--designs", "80", "--pop", "20", "--focus", "40", "--no-robustness",
               "--quiet", "--workspace-spacing", "12", "--out", str(out)])
    assert rc == 0
    pick = FalconParams.load(out / "pick.toml")
    front = json.loads((out / "front.json").read_text(),
                       parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    k = front["pick"]["index"]
    assert math.isclose(pick.mount_z * 1e3, front["front"][k]["z_mm"])
    assert math.isclose(pick.a * 1e3, front["front"][k]["a_mm"])
    json.loads((out / "summary.json").read_text(),
               parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert (out / "front.png").stat().st_size > 0 and (out / "maps_pick.png").exists()
    rc = main(["design", "--front", str(out / "front.json"), "--index", "0",
               "--workspace-spacing", "12", "--out", str(out)])
    assert rc == 0
    assert FalconParams.load(out / "design_0.toml").name == "design-0"


@pytest.mark.slow
def test_dask_workers_give_the_local_figures(cloud):
    from falcon_twin.optimize.distributed import local_cluster

    space = load_space()
    rng = np.random.default_rng(5)
    X = space.lower + rng.random((12, len(space.names))) * (space.upper - space.lower)
    local = Designer(space, cloud[::5], Settings(hazard_samples=256))
    cluster, client = local_cluster(n_workers=2, threads_per_worker=1)
    try:
        remote = Designer(space, cloud[::5], Settings(hazard_samples=256), client=client,
                          chunk=5)
        a = local.raw(local.packed(X))
        b = remote.raw(remote.packed(X))
        from falcon_twin.optimize.design.problem import _evaluate_chunk

        def threads_in_task(P):
            import numba

            _evaluate_chunk(local.cloud, local.hazard, P, local.settings, local.tau_max, True)
            return numba.get_num_threads()

        threads = client.gather([client.submit(threads_in_task, local.packed(X[:2]), pure=False)
                                 for _ in range(4)])
    finally:
        client.close()
        cluster.close()
    np.testing.assert_array_equal(a, b)
    assert set(threads) == {1}  # one numba thread per worker task


def test_both_packing_paths_agree_with_c_s_phi_variables(cloud, tmp_path):
    # A design space with c, s and phi as variables: the batched packing (Designer) and the
    # packing of its saved FalconParams give the same figures.
    f = tmp_path / "b.toml"
    f.write_text("[bounds]\na = [60, 150]\nb = [100, 250]\nd = [10, 30]\nr = [40, 120]\n"
                 "pv0 = [20, 60]\nz = [120, 250]\nknee_max = [140, 170]\nc = [5, 25]\n"
                 "s = [15, 35]\nphi = [-20, 20]\n")
    space = load_space(f)
    d = Designer(space, cloud[::6], Settings(hazard_samples=64))
    x = np.array([0.1, 0.18, 0.015, 0.07, 0.03, 0.18, math.radians(160), 0.012, 0.03,
                  math.radians(12)])
    t = d.table(x[None, :], d.packed(x[None, :]))
    p = space.params(x, name="v")
    row = d.evaluate_params(p)
    assert t["coverage"][0] > 0.3
    for k in ("coverage", "force_min_N", "force_median_N", "step_mm", "inv_cond_min",
              "hazard_det_min"):
        assert math.isclose(t[k][0], row[k], rel_tol=1e-12), k
    np.testing.assert_allclose(space.vector(p), x, atol=1e-12)


def test_robustness_cases(cloud):
    from falcon_twin.optimize.design import robustness

    space = load_space()
    p = FalconParams.preset("optimized").replace(mount_z=0.145)
    out = robustness(space, Settings(hazard_samples=64), p, seeds=(2017,), collapse=0.95)
    nominal = Designer(space, cloud, Settings(hazard_samples=64)).evaluate_params(p)
    assert out["seeds"][0]["coverage"] == nominal["coverage"]  # seed 2017 is the default cloud
    assert sum(c["poses"] for c in out["leave_one_patient_out"]) == len(cloud)
    assert len(out["placement"]) == 26
    worst = min(c["coverage"] for g in ("seeds", "leave_one_patient_out", "placement")
                for c in out[g])
    assert out["worst_coverage"] == worst and out["flagged"] == (worst < 0.95)
    json.dumps(out, allow_nan=True)

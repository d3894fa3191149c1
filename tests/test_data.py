"""Pose clouds: eq 4 mean, file loading with per-row errors, base frame, synthetic cloud."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from falcon_twin.data import (
    CloudFormatError,
    PoseCloud,
    QuaternionError,
    SyntheticSpec,
    average_frame,
    base_frame,
    load_cloud,
    mean_quaternion,
    save_cloud,
    synthetic_cloud,
    to_base_frame,
    to_matrix,
)


def _angle(q1, q2):
    return 2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mean_quaternion_matches_scipy_rotation_mean(seed):
    rng = np.random.default_rng(seed)
    centre = Rotation.from_rotvec(rng.normal(size=3) * 2.0)
    R = Rotation.from_rotvec(rng.normal(size=(400, 3)) * 0.1) * centre
    q = R.as_quat(scalar_first=True)
    q[rng.random(len(q)) < 0.5] *= -1  # trackers may report q or -q
    m = mean_quaternion(q)
    ref = R.mean().as_quat(scalar_first=True)
    # eq 4 (chordal mean in S3) and scipy's (chordal mean in SO(3)) differ only at third order
    # in the spread: here (0.17 rad RMS) up to 4e-5 rad; a wrong sign handling gives > 0.05.
    assert _angle(m, ref) < 1e-4
    assert m[0] >= 0


def test_mean_quaternion_of_two_is_the_exact_midpoint():
    q1 = Rotation.from_rotvec([0.0, 0.0, 0.0]).as_quat(scalar_first=True)
    q2 = Rotation.from_rotvec([0.0, 0.0, 1.2]).as_quat(scalar_first=True)
    m = mean_quaternion(np.stack([q1, -q2]))
    np.testing.assert_allclose(m, Rotation.from_rotvec([0, 0, 0.6]).as_quat(scalar_first=True),
                               atol=1e-14)


def test_mean_quaternion_is_sign_invariant_and_naive_eq4_is_not():
    rng = np.random.default_rng(5)
    R = Rotation.from_rotvec(rng.normal(size=(50, 3)) * 0.3) * Rotation.from_rotvec([1, 0, 0])
    q = R.as_quat(scalar_first=True)
    flipped = q * np.where(rng.random(50) < 0.5, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(mean_quaternion(flipped), mean_quaternion(q), atol=1e-14)
    naive = flipped.sum(0) / np.linalg.norm(flipped.sum(0))
    assert _angle(naive, mean_quaternion(q)) > 0.05  # why the sign handling matters


def test_mean_quaternion_bad_input():
    with pytest.raises(QuaternionError, match="shape"):
        mean_quaternion(np.zeros((3, 3)))
    with pytest.raises(QuaternionError, match="non-finite"):
        mean_quaternion([[1.0, 0, 0, np.nan]])
    with pytest.raises(QuaternionError, match="zero quaternion"):
        mean_quaternion([[0.0, 0, 0, 0]])


def _small_cloud(n=30, seed=0):
    rng = np.random.default_rng(seed)
    q = Rotation.from_rotvec(rng.normal(size=(n, 3)) * 0.2).as_quat(scalar_first=True)
    return PoseCloud(np.arange(n) * 0.1, rng.normal(size=(n, 3)) * 0.05, q,
                     np.repeat([1, 2, 3], n // 3))


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_round_trip(tmp_path, suffix):
    cloud = _small_cloud()
    back = load_cloud(save_cloud(cloud, tmp_path / f"c{suffix}"))
    np.testing.assert_allclose(back.position, cloud.position, rtol=0, atol=1e-15)
    np.testing.assert_allclose(back.quaternion, cloud.quaternion, atol=1e-15)
    np.testing.assert_array_equal(back.patient, cloud.patient)
    assert not back.synthetic


def _write(tmp_path, rows, header="time,x_mm,y_mm,z_mm,eta,eps_x,eps_y,eps_z,patient"):
    p = tmp_path / "t.csv"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    return p


def test_csv_every_bad_row_is_reported(tmp_path):
    rows = [
        "0.0,1,2,3,1,0,0,0,1",
        "0.1,1,2,3,nan,0,0,0,1",  # line 3: NaN quaternion
        "0.2,1,2,3,0.9,0,0,0,1",  # line 4: non-unit
        "0.3,1,2,3,1,0,0,0,1",
        "0.4,1,2,abc,1,0,0,0,1",  # line 6: not a number
        "0.5,1,2,3,1,0,0,0,1.5",  # line 7: patient not an integer
    ]
    with pytest.raises(CloudFormatError) as exc:
        load_cloud(_write(tmp_path, rows))
    msg = str(exc.value)
    assert "line 6: z_mm = 'abc' is not a number" in msg
    assert "line 7: patient = '1.5'" in msg
    rows[4] = "0.4,1,2,3,1,0,0,0,1"
    rows[5] = "0.5,1,2,3,1,0,0,0,1"
    with pytest.raises(CloudFormatError) as exc:
        load_cloud(_write(tmp_path, rows))
    msg = str(exc.value)
    assert "2 bad entries among 6 rows" in msg
    assert "line 3: quaternion" in msg and "not finite" in msg
    assert "line 4: quaternion" in msg and "norm 0.9" in msg


def test_csv_missing_column_and_aliases(tmp_path):
    with pytest.raises(CloudFormatError, match="missing column.*eps_z"):
        load_cloud(_write(tmp_path, ["0,1,2,3,1,0,0"], header="time,x,y,z,eta,eps_x,eps_y"))
    c = load_cloud(_write(tmp_path, ["0,1,2,3,0,0,0,1"], header="t,x,y,z,qw,qx,qy,qz"))
    np.testing.assert_allclose(c.position, [[1e-3, 2e-3, 3e-3]])
    assert c.patient.tolist() == [0]
    with pytest.raises(CloudFormatError, match="header only"):
        load_cloud(_write(tmp_path, []))
    with pytest.raises(CloudFormatError, match="fields, header has"):
        load_cloud(_write(tmp_path, ["0,1,2,3,1,0,0,0"]))


def test_npz_bad_arrays(tmp_path):
    p = tmp_path / "bad.npz"
    np.savez(p, time=np.zeros(2), position_mm=np.zeros((2, 3)))
    with pytest.raises(CloudFormatError, match="missing array.*quaternion"):
        load_cloud(p)
    q = np.array([[1.0, 0, 0, 0], [2.0, 0, 0, 0]])
    np.savez(p, time=np.zeros(2), position_mm=np.zeros((2, 3)), quaternion=q)
    with pytest.raises(CloudFormatError, match="row 1: quaternion.*norm 2"):
        load_cloud(p)
    with pytest.raises(CloudFormatError, match="unknown cloud format"):
        load_cloud(_write(tmp_path, []).rename(tmp_path / "x.txt"))
    with pytest.raises(FileNotFoundError):
        load_cloud(tmp_path / "none.csv")


def test_synthetic_cloud_is_deterministic_labelled_and_sized(tmp_path):
    a = synthetic_cloud()
    b = synthetic_cloud()
    assert len(a) == 10954 and len(a.patients) == 22
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.quaternion, b.quaternion)
    assert a.synthetic and "SYNTHETIC" in a.label()
    assert load_cloud(save_cloud(a, tmp_path / "s.csv")).synthetic
    assert load_cloud(save_cloud(a, tmp_path / "s.npz")).synthetic
    c = synthetic_cloud(seed=3)
    assert not np.array_equal(a.position, c.position)


def test_synthetic_cloud_shape_in_base_frame():
    xyz, R = to_base_frame(synthetic_cloud())
    np.testing.assert_allclose(xyz.mean(0), 0.0, atol=1e-12)  # origin at the mean position
    spread = xyz.std(0)
    assert spread[0] > spread[1] > spread[2]  # x along the largest displacement (sec 4.2)
    # The probe's longitudinal axis (z column) stays near the base z axis: arched sweeps.
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 2], -1, 1)))
    assert np.median(tilt) < 30 and tilt.max() < 60


def test_base_frame_does_not_depend_on_the_tracker_placement():
    a = synthetic_cloud(n_poses=2000, n_patients=4)
    moved = synthetic_cloud(n_poses=2000, n_patients=4,
                            tracker_pose=((-2.0, 0.4, 0.9), (0.5, -0.3, 2.0)))
    assert not np.allclose(a.position, moved.position)
    xa, Ra = to_base_frame(a)
    xb, Rb = to_base_frame(moved)
    np.testing.assert_allclose(xa, xb, atol=1e-9)
    np.testing.assert_allclose(Ra, Rb, atol=1e-9)


def test_average_frame_of_a_constant_orientation():
    q = Rotation.from_rotvec([0.2, -0.5, 1.0]).as_quat(scalar_first=True)
    c = PoseCloud(np.arange(4.0), np.eye(4, 3), np.tile(-q, (4, 1)), np.zeros(4, int))
    f = average_frame(c)
    np.testing.assert_allclose(f.rotation, to_matrix(q), atol=1e-14)
    np.testing.assert_allclose(f.origin, np.eye(4, 3).mean(0))
    assert base_frame(c, align_xy=False).rotation.tolist() == f.rotation.tolist()


def test_spec_validation():
    with pytest.raises(ValueError, match="n_poses"):
        SyntheticSpec(n_poses=10)
    with pytest.raises(CloudFormatError, match="empty"):
        PoseCloud(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0))
    with pytest.raises(ValueError, match="patient 99"):
        _small_cloud().select(99)


def test_duplicated_and_decreasing_times_are_reported_per_row(tmp_path):
    import warnings

    from falcon_twin.data import CloudTimeWarning

    rows = [
        "0.0,1,2,3,1,0,0,0,1",
        "0.0,1,2,3,1,0,0,0,2",  # line 3: another patient may share a time
        "0.1,1,2,3,1,0,0,0,1",
        "0.1,1,2,3,1,0,0,0,1",  # line 5: duplicates line 4 (patient 1)
        "0.2,1,2,3,1,0,0,0,2",
        "0.05,1,2,3,1,0,0,0,1",  # line 7: decreasing (patient 1, after 0.1 at line 4)
        "0.3,1,2,3,1,0,0,0,1",
        "0.3,1,2,3,1,0,0,0,2",
    ]
    path = _write(tmp_path, rows)
    with pytest.warns(CloudTimeWarning) as rec:
        cloud = load_cloud(path)
    assert len(cloud) == 8  # kept, not dropped
    assert cloud.time_issues == (
        "line 5: patient 1 time 0.1 s duplicates line 4",
        "line 7: patient 1 time 0.05 s is below 0.1 s at line 4 (decreasing)",
    )
    msg = str(rec[0].message)
    assert "2 rows with a duplicated or decreasing time" in msg and "line 7" in msg
    with pytest.raises(CloudFormatError, match="strict: refused") as exc:
        load_cloud(path, strict=True)
    assert "line 5: patient 1" in str(exc.value) and "line 7: patient 1" in str(exc.value)
    # NPZ rows are numbered from 0; an ordered file loads silently, also when strict
    cloud = _small_cloud()
    t = cloud.time.copy()
    t[5] = t[4]
    bad = PoseCloud(t, cloud.position, cloud.quaternion, cloud.patient)
    with pytest.warns(CloudTimeWarning):
        back = load_cloud(save_cloud(bad, tmp_path / "b.npz"))
    assert back.time_issues == (f"row 5: patient {cloud.patient[5]} time {t[5]:.6g} s "
                                "duplicates row 4",)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ok = load_cloud(save_cloud(cloud, tmp_path / "ok.csv"), strict=True)
        assert ok.time_issues == ()
        load_cloud(save_cloud(synthetic_cloud(n_poses=400, n_patients=3),
                              tmp_path / "s.npz"), strict=True)


def test_design_cloud_carries_the_orientations_to_the_optimiser():
    from falcon_twin import FalconParams
    from falcon_twin.data import DesignCloud, design_cloud
    from falcon_twin.optimize import Grid, grid_search

    cloud = synthetic_cloud(n_poses=300, n_patients=2)
    dc = design_cloud(cloud)
    xyz, R = to_base_frame(cloud)
    assert isinstance(dc, DesignCloud) and len(dc) == 300
    np.testing.assert_array_equal(np.asarray(dc), xyz)
    np.testing.assert_array_equal(dc.rotation, R)
    np.testing.assert_array_equal(dc.probe_axis, R[:, :, 2])
    np.testing.assert_array_equal(dc.patient, cloud.patient)
    np.testing.assert_array_equal(dc.time, cloud.time)
    assert "SYNTHETIC" in dc.label
    p = FalconParams.preset("optimized")
    grid = Grid(a=[p.a], b=[p.b], d=[p.d], r=[p.r], pv0=[p.pv0], z=[0.1, 0.15])
    res = grid_search(p, grid, dc)
    assert res.cloud is dc and res.cloud_label == dc.label
    np.testing.assert_array_equal(res.cloud.rotation, R)
    plain = grid_search(p, grid, xyz)
    assert plain.cloud is None
    np.testing.assert_array_equal(res.reached, plain.reached)
    np.testing.assert_array_equal(res.mean_w, plain.mean_w)
    with pytest.raises(ValueError, match="DesignCloud needs"):
        DesignCloud(xyz, R[:5], dc.patient, dc.time, dc.frame)

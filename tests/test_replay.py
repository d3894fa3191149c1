"""Replay poses and scene, without a browser (see test_replay_browser.py for Chromium)."""

import meshcat.geometry as mg
import mujoco
import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.cli import main
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.model import compile_model, home_position, loop_misfit, names
from falcon_twin.replay import frame_times, poses_from_theta1
from falcon_twin.replay.scene import _Y_TO_Z, body_transforms


@pytest.fixture(scope="module")
def params():
    return FalconParams.preset("original")


@pytest.fixture(scope="module")
def model(params):
    return compile_model(params)


def test_poses_close_every_loop_and_reproduce_theta1(params, model):
    home = home_position(params)
    xyz = home + np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.01], [-0.015, 0.02, -0.01]])
    th1 = kinematics.inverse(params, xyz).theta1
    frames = poses_from_theta1(model, params, th1)
    assert frames.ok.all()
    np.testing.assert_allclose(frames.xyz, xyz, atol=1e-9)
    data = mujoco.MjData(model)
    for q in frames.qpos:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        assert loop_misfit(model, data) < 1e-9  # the rods meet the platform balls
    adr = [model.joint(names.motor_joint(i)).qposadr[0] for i in names.LEGS]
    np.testing.assert_allclose(frames.qpos[:, adr], th1, atol=1e-12)
    # the home pose is the model's own home keyframe
    key = model.key(names.HOME_KEY).qpos
    np.testing.assert_allclose(frames.qpos[0], key, atol=1e-9)


def test_unreachable_angles_hold_the_last_good_pose(params, model):
    good = kinematics.inverse(params, home_position(params)).theta1
    frames = poses_from_theta1(model, params, np.stack([good, [3.0, -3.0, 3.0]]))
    assert frames.ok.tolist() == [True, False]
    np.testing.assert_allclose(frames.qpos[1], frames.qpos[0])


def test_body_transforms_follow_mujoco(params, model):
    frames = poses_from_theta1(model, params,
                               kinematics.inverse(params, home_position(params)).theta1)
    plat = model.body(names.PLATFORM).id
    T = body_transforms(model, frames.qpos, [plat])
    np.testing.assert_allclose(T[0, 0, :3, 3], frames.xyz[0], atol=1e-12)
    # three.js cylinders lie along y; the fixed rotation puts them on MuJoCo's z
    np.testing.assert_allclose(_Y_TO_Z[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    with pytest.raises(ValueError, match="qpos must have shape"):
        body_transforms(model, np.zeros((2, 3)), [plat])
    assert mg.Cylinder(1.0, 0.1).height == 1.0


def _log(path, params, n=50):
    th = kinematics.inverse(params, home_position(params)).theta1
    with RunLogWriter(path, params, backend="sim") as log:
        for k in range(n):
            log.append(time=0.01 * k, mode="pwm", command=np.zeros(3), counts=np.zeros(3),
                       theta1=th, theta1_dot=np.zeros(3))
    return path


def test_frame_times_and_bad_input(params, tmp_path):
    log = RunLog.load(_log(tmp_path / "a.csv", params))
    t = frame_times(log, 30.0)
    assert t[0] == 0.0 and t[-1] <= 0.49 + 1e-12 and np.allclose(np.diff(t), 1 / 30)
    with pytest.raises(ValueError, match="fps must be positive"):
        frame_times(log, 0.0)


def test_cli_writes_a_self_contained_page(params, tmp_path, capsys):
    log = _log(tmp_path / "a.csv", params)
    out = tmp_path / "page.html"
    assert main(["replay", str(log), str(log), "--html", str(out)]) == 0
    html = out.read_text()
    assert "MeshCat.Viewer" in html and "set_animation" not in html[:100]
    assert html.count("handle_command_bytearray") > 20  # geometry, transforms, animation
    assert main(["replay", str(tmp_path / "missing.csv"), "--html", str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err

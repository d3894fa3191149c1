"""Replay poses and scene, without a browser (see test_replay_browser.py for Chromium)."""

import os

import meshcat.geometry as mg
import mujoco
import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.cli import main
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.model import compile_model, loop_misfit, names, poses_from_theta1
from falcon_twin.replay import frame_times
from falcon_twin.replay.scene import _Y_TO_Z, body_transforms
from falcon_twin.workspace import home_position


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


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as /proc/net/tcp*) listening on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = open(table).read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            addr, p = local.rsplit(":", 1)
            if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                out.append(addr)
    return out


def test_server_listens_on_loopback_only_and_stops(params, tmp_path):
    from falcon_twin.replay import build, page_url, shutdown

    vis = build([RunLog.load(_log(tmp_path / "a.csv", params))], play=False)
    proc = vis.window.server_proc
    try:
        url = page_url(vis)
        port = int(url.split(":")[2].split("/")[0])
        assert url.startswith("http://127.0.0.1:") and url.endswith("/static/replay.html")
        addrs = _listening(port)
        assert addrs == ["0100007F"]  # 127.0.0.1, and nothing on 0.0.0.0 or [::]
        import urllib.request

        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert 'id="falcon-hud"' in page and "FALCON_REPLAY" in page
    finally:
        shutdown(vis)
    assert proc.poll() is not None and _listening(port) == []


def _children(pid: int) -> list[int]:
    kids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = open(f"/proc/{d}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                kids.append(int(d))
    return kids


def test_cli_replay_stops_its_server_on_sigterm(params, tmp_path):
    import signal
    import subprocess
    import sys

    log = _log(tmp_path / "a.csv", params)
    cli = subprocess.Popen([sys.executable, "-c", "import sys; from falcon_twin.cli import main;"
                            " sys.exit(main())", "replay", str(log)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = cli.stdout.readline()  # blocks until the server is up (or the CLI died)
        assert line.startswith("replay at http://127.0.0.1:"), (line, cli.stderr.read())
        servers = _children(cli.pid)
        assert len(servers) == 1
        cli.send_signal(signal.SIGTERM)
        assert cli.wait(timeout=20) == 0
    finally:
        if cli.poll() is None:
            cli.kill()
            cli.wait()
    assert not os.path.exists(f"/proc/{servers[0]}")  # stopped and reaped, no orphan left


def test_guidance_metadata_is_drawn_and_old_logs_load(params, tmp_path):
    from falcon_twin.experiments.guidance import _perforations_meta, _scene_meta
    from falcon_twin.guidance.plan import twelve_core
    from falcon_twin.guidance.run import default_regions
    from falcon_twin.replay.replay import scene_perforations, scene_regions, scene_targets

    plan = twelve_core(params=params).subset(3)
    regions = default_regions(plan)
    th = kinematics.inverse(params, home_position(params)).theta1
    path = tmp_path / "g.csv"

    class Run:  # the fields _perforations_meta reads
        perforation_xyz = plan.positions[:2] + 1e-4
        perforation_time = np.array([0.1, 0.3])
        perforation_index = np.array([0, 1])

    with RunLogWriter(path, params, backend="sim", experiment="guidance", mode="guidance",
                      **_scene_meta(plan, regions, None)) as w:
        for k in range(20):
            w.append(time=0.02 * k, mode="pwm", command=np.zeros(3), counts=np.zeros(3),
                     theta1=th, theta1_dot=np.zeros(3), reference=plan.positions[0])
        w.add_meta(perforations=_perforations_meta(Run))
    log = RunLog.load(path)
    assert len(log) == 20 and log.meta["truncated_rows"] == 0
    names, pos, axes = scene_targets(log.meta)
    assert names == plan.names
    np.testing.assert_allclose(pos, plan.positions, atol=1e-12)
    np.testing.assert_allclose(axes, plan.axes, atol=1e-12)
    got = scene_regions(log.meta)
    assert [r["type"] for r in got] == ["halfspace", "sphere"]
    np.testing.assert_allclose(got[1]["center"], regions[1].center, atol=1e-12)
    perf, when = scene_perforations(log.meta)
    np.testing.assert_allclose(perf, Run.perforation_xyz, atol=1e-12)
    np.testing.assert_allclose(when, [0.1, 0.3])
    # a log of before this metadata: targets without axes, nothing else
    old = {"targets_mm": (plan.positions * 1e3).tolist()}
    assert scene_targets(old)[2] is None and len(scene_targets(old)[1]) == 3
    assert scene_regions(old) == [] and len(scene_perforations(old)[0]) == 0
    # the page: targets, regions and perforations drawn, a colour bar in mm
    out = tmp_path / "g.html"
    assert main(["replay", str(path), "--html", str(out)]) == 0
    html = out.read_text()
    assert '"targets": 3' in html and '"regions": 2' in html and '"perforations": 2' in html
    assert 'id="falcon-colorbar"' in html and "tracking error" in html and "(mm)" in html


def test_error_colors_and_tracking_error(params, tmp_path):
    from falcon_twin.replay.replay import ERROR_COLORS, _rgb, error_colors, tracking_error

    c = error_colors(np.array([0.0, 5.0, 10.0, 20.0, np.nan]), 10.0)
    np.testing.assert_allclose(c[0], _rgb(ERROR_COLORS[0]))
    np.testing.assert_allclose(c[2], _rgb(ERROR_COLORS[-1]))
    np.testing.assert_allclose(c[3], c[2])  # clipped above vmax
    np.testing.assert_allclose(c[4], c[0])
    with pytest.raises(ValueError, match="vmax must be positive"):
        error_colors(np.zeros(2), 0.0)
    home = home_position(params)
    th = kinematics.inverse(params, home).theta1
    with RunLogWriter(tmp_path / "e.csv", params, backend="sim") as w:
        w.append(time=0.0, mode="pwm", command=np.zeros(3), counts=np.zeros(3), theta1=th,
                 theta1_dot=np.zeros(3), reference=home + [0.003, 0.004, 0.0], xyz_true=home)
        w.append(time=0.1, mode="pwm", command=np.zeros(3), counts=np.zeros(3), theta1=th,
                 theta1_dot=np.zeros(3), xyz_estimate=home, reference=home)
    np.testing.assert_allclose(tracking_error(RunLog.load(tmp_path / "e.csv")), [0.005, 0.0],
                               atol=1e-9)


def test_platform_path_from_the_angles_when_no_position_is_logged(params, tmp_path):
    from falcon_twin.replay.replay import _platform

    log = RunLog.load(_log(tmp_path / "a.csv", params, n=5))  # angles only (hardware-like)
    assert not np.isfinite(log.xyz_true).any() and not np.isfinite(log.xyz_estimate).any()
    np.testing.assert_allclose(_platform(log), np.tile(home_position(params), (5, 1)),
                               atol=1e-9)

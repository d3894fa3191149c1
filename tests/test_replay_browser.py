"""The replay page in real headless Chromium: loads without console errors, two animation
frames show the robot, differ from each other and are not blank."""

import io
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.replay import write_html
from falcon_twin.workspace import home_position


@pytest.fixture(autouse=True)
def _chromium():
    if shutil.which("chromium") is None:
        pytest.fail("Debian's chromium is not installed (make test installs it through "
                    "scripts/system-deps.sh)")

ROD_RGB = np.array([0.85, 0.55, 0.15])  # falcon_twin.model.mjcf rods


def circle_log(path, params, phase=0.0, n=1500, dt=0.002, radius=0.025):
    """A kinematic run: the platform on a circle around home, angles from the IGM."""
    home = home_position(params)
    t = np.arange(n) * dt
    w = 2 * np.pi / (n * dt)
    ref = home + np.stack([radius * np.cos(w * t + phase), radius * np.sin(w * t + phase),
                           0.015 * np.sin(2 * w * t)], axis=-1)
    th = kinematics.inverse(params, ref).theta1
    with RunLogWriter(path, params, backend="sim") as log:
        for k in range(n):
            log.append(time=t[k], mode="velocity", command=np.zeros(3), counts=np.zeros(3),
                       theta1=th[k], theta1_dot=np.zeros(3), reference=ref[k],
                       xyz_true=ref[k], theta1_true=th[k])
    return RunLog.load(path)


def _orange(img: np.ndarray) -> np.ndarray:
    """Pixels of the rods' orange, lit or in shade (red > green > blue, well apart)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r - b > 0.35) & (r > g + 0.1) & (g > b + 0.1)


def _image(png: bytes) -> np.ndarray:
    return mpimg.imread(io.BytesIO(png), format="png")[..., :3]


@pytest.mark.slow
def test_replay_page_in_headless_chromium(tmp_path):
    from cdp_browser import run

    params = FalconParams.preset("original")
    page_path = write_html([circle_log(tmp_path / "a.csv", params),
                            circle_log(tmp_path / "b.csv", params, phase=1.5)],
                           tmp_path / "replay.html")
    html = page_path.read_text()
    assert "<script src=" not in html  # self-contained: no external script

    async def script(page):
        await page.pump(1.0)
        for _ in range(200):  # the scene's commands are applied asynchronously
            if await page.evaluate("viewer.animator.actions.length") > 0:
                break
            await page.pump(0.05)
        info = await page.evaluate(
            "({n: viewer.animator.actions.length, d: viewer.animator.actions[0]._clip.duration})")
        shots = []
        for t in (0.0, 0.5 * info["d"]):
            await page.evaluate(f"viewer.animator.pause(); viewer.animator.seek({t}); "
                                "viewer.render(); 1")
            await page.pump(0.3)
            shots.append(await page.screenshot())
        await page.evaluate('viewer.set_property(["meshcat", "ghost"], "visible", false); '
                            "viewer.render(); 1")
        await page.pump(0.3)
        shots.append(await page.screenshot())  # the same frame without the ghost
        await page.pump(0.3)
        return info, shots, page.errors

    info, shots, errors = run(page_path.as_uri(), script)
    assert errors == []
    assert info["n"] > 10  # one track per moving body, robot and ghost
    assert info["d"] == pytest.approx(3.0 - 1 / 30, abs=0.05)  # log time at 30 fps
    a, b, no_ghost = (_image(s) for s in shots)
    for img in (a, b):
        assert img.std() > 0.02  # not blank
        rod = np.linalg.norm(img - ROD_RGB, axis=-1) < 0.12  # the robot's orange rods
        assert rod.sum() > 200
    changed = np.abs(a - b).max(axis=-1) > 0.1
    assert changed.sum() > 200  # the robot moved between the two frames
    ghost = np.abs(b - no_ghost).max(axis=-1) > 0.05
    assert 100 < ghost.sum() < changed.sum() * 3  # the translucent ghost is drawn


def guidance_log(path, params, n=1000, dt=0.002):
    """A guidance-like run: the platform lags a circle (a tracking error that varies), with
    the targets, regions and perforations the guidance experiment records."""
    from falcon_twin.experiments.guidance import _region_json
    from falcon_twin.regions import HalfSpace, Sphere

    home = home_position(params)
    t = np.arange(n) * dt
    w = 2 * np.pi / (n * dt)
    ref = home + np.stack([0.02 * np.cos(w * t), 0.02 * np.sin(w * t), 0 * t], axis=-1)
    x = home + np.stack([0.02 * np.cos(w * t - 0.3), 0.02 * np.sin(w * t - 0.3), 0 * t], -1)
    th = kinematics.inverse(params, x).theta1
    targets = home + np.array([[0.02, 0.0, 0.0], [0.0, 0.02, 0.0], [-0.02, 0.0, 0.0]])
    regions = [HalfSpace(point=home + [0, 0, 0.01], normal_out=(0.0, 0.0, -1.0)),
               Sphere(center=home + [0.005, 0.0, 0.0], radius=0.004)]
    meta = {"experiment": "guidance", "mode": "guidance",
            "targets": {"names": ["A", "B", "C"], "positions_mm": (targets * 1e3).tolist(),
                        "axes": [[0.17, 0.0, 0.98], [0.0, 0.0, 1.0], [-0.17, 0.0, 0.98]]},
            "regions": [_region_json(r) for r in regions]}
    with RunLogWriter(path, params, backend="sim", **meta) as log:
        for k in range(n):
            log.append(time=t[k], mode="velocity", command=np.zeros(3), counts=np.zeros(3),
                       theta1=th[k], theta1_dot=np.zeros(3), reference=ref[k],
                       xyz_true=x[k], theta1_true=th[k])
        log.add_meta(perforations={"positions_mm": (targets[:2] * 1e3).tolist(),
                                   "time_s": [0.4, 1.2], "target_index": [0, 1]})
    return RunLog.load(path)


async def _loaded(page):
    for _ in range(300):  # the scene's commands are applied asynchronously
        if await page.evaluate("typeof viewer !== 'undefined' && "
                               "viewer.animator.actions.length > 0 && "
                               "document.getElementById('fr-time').textContent"
                               ".startsWith('t =')"):
            return
        await page.pump(0.05)
    raise AssertionError("the replay page did not load its animation")


def _overlay_checks(url, shot_dir=None):
    """Opens ``url`` in headless Chromium: the controls, readout, legend and colour bar;
    pictures for the views and two times; returns (info, images, errors)."""
    from cdp_browser import run

    async def script(page):
        await page.pump(0.5)
        await _loaded(page)
        info = await page.evaluate("""(function () {
          var q = function (s) { return document.querySelector(s); };
          var txt = function (s) { var e = q(s); return e ? e.textContent : null; };
          return {views: Array.from(document.querySelectorAll("#falcon-hud button[data-view]"))
                    .map(function (b) { return b.getAttribute("data-view"); }),
                  play: txt("#fr-play"), speed: q("#fr-speed") ? q("#fr-speed").value : null,
                  time: txt("#fr-time"), runs: txt("#fr-runs"), legend: txt("#fr-legend"),
                  colorbar: txt("#falcon-colorbar"), title: document.title,
                  targets: Object.keys(viewer.scene_tree.find(["meshcat", "targets"])
                                       .children).length,
                  regions: Object.keys(viewer.scene_tree.find(["meshcat", "regions"])
                                       .children).length};
        })()""")
        shots = {}

        async def shot(name):
            await page.pump(0.3)
            shots[name] = await page.screenshot()
            if shot_dir is not None:
                (shot_dir / f"{name}.png").write_bytes(shots[name])

        await page.evaluate("falconReplay.pause(); 1")  # it plays on load
        info["paused_first"] = not await page.evaluate("viewer.animator.playing")
        await page.evaluate("viewer.animator.seek(0.2); 1")
        await shot("front_before")
        for v in ("default", "front", "side", "top"):
            await page.evaluate(f"document.querySelector('button[data-view={v}]').click(); 1")
            await shot(v)
        t_paused = await page.evaluate("falconReplay.time()")
        await page.evaluate("document.getElementById('fr-speed').value = '2';"
                            "document.getElementById('fr-speed').dispatchEvent("
                            "new Event('change')); document.getElementById('fr-play').click();"
                            " 1")
        for _ in range(600):  # until the readout has moved on (bounded, no timing asserted)
            await page.pump(0.05)
            if await page.evaluate(f"falconReplay.time() > {t_paused} + 0.3"):
                break
        info["playing"] = await page.evaluate("viewer.animator.playing")
        await page.evaluate("falconReplay.pause(); 1")
        info["readout_later"] = await page.evaluate("document.getElementById('fr-time')"
                                                    ".textContent")
        info["t_paused"] = t_paused
        info["t_later"] = await page.evaluate("falconReplay.time()")
        info["hash"] = await page.evaluate("window.location.hash")
        info["scale"] = await page.evaluate("viewer.animator.mixer.timeScale")
        await shot("later")
        return info, {k: _image(v) for k, v in shots.items()}, page.errors

    return run(url, script)


@pytest.mark.slow
def test_replay_page_controls_legend_colorbar_and_guidance(tmp_path):
    params = FalconParams.preset("original")
    page_path = write_html([guidance_log(tmp_path / "g.csv", params, n=3000),
                            circle_log(tmp_path / "ghost.csv", params, n=800)],
                           tmp_path / "replay.html")
    info, img, errors = _overlay_checks(page_path.as_uri(), tmp_path)
    assert errors == []
    assert info["views"] == ["default", "front", "side", "top", "close"]
    assert info["play"] in ("Play", "Pause") and info["speed"] == "1"  # before 2x
    assert "robot" in info["runs"] and "g" in info["runs"]
    assert "ghost (translucent): ghost" in info["runs"]
    for word in ("reference", "tracking error", "targets (3), probe axes",
                 "perforations (2)", "forbidden regions (2)"):
        assert word in info["legend"], word
    assert "tracking error (mm)" in info["colorbar"] and "10" in info["colorbar"]
    assert info["targets"] == 3 and info["regions"] == 2
    assert "g (ghost ghost)" in info["title"]
    # the readout follows the log: log time after playing at 2x, and written into #t= on pause
    assert info["paused_first"]
    assert info["playing"], info
    assert info["t_later"] > info["t_paused"] + 0.3, info
    assert info["readout_later"] == f"t = {info['t_later']:.3f} s"
    assert info["hash"] == f"#t={info['t_later']:.3f}" and info["scale"] == 2.0
    # each view button changes the picture; the robot is in every one of them
    names = ("default", "front", "side", "top")
    for a in names:
        assert _orange(img[a]).sum() > 200, a
        for b in names:
            if a < b:
                assert (np.abs(img[a] - img[b]).max(axis=-1) > 0.1).sum() > 500, (a, b)
    # time advancing moves the robot in the same view
    assert (np.abs(img["top"] - img["later"]).max(axis=-1) > 0.1).sum() > 100
    # the robot fills about half the frame's height at the default view
    rows = np.flatnonzero(_orange(img["default"]).any(axis=1))
    assert 0.25 < (rows[-1] - rows[0]) / img["default"].shape[0] < 0.8


@pytest.mark.slow
def test_seek_from_the_address(tmp_path):
    from cdp_browser import run

    params = FalconParams.preset("original")
    page_path = write_html([circle_log(tmp_path / "a.csv", params, n=600)], tmp_path / "r.html")

    async def script(page):
        await page.pump(0.5)
        await _loaded(page)
        for _ in range(100):
            if (await page.evaluate("document.title")).startswith("replay ready"):
                break
            await page.pump(0.05)
        await page.pump(0.2)
        return (await page.evaluate("[falconReplay.time(), viewer.animator.playing,"
                                    " document.getElementById('fr-time').textContent]"),
                page.errors)

    (t, playing, readout), errors = run(page_path.as_uri() + "#t=0.7", script)
    assert errors == [] and not playing
    assert t == pytest.approx(0.7, abs=1e-6) and readout == "t = 0.700 s"


@pytest.mark.slow
def test_served_page_on_loopback(tmp_path):
    """The page the replay server serves (scene over its websocket): the same controls, the
    robot drawn, the TRUS probe when asked for, no console errors."""
    from cdp_browser import run

    from falcon_twin.replay import build, page_url, shutdown

    params = FalconParams.preset("original")
    vis = build([circle_log(tmp_path / "a.csv", params, n=600)], probe=True)
    try:
        url = page_url(vis)
        assert url.startswith("http://127.0.0.1:")

        async def script(page):
            await page.pump(0.5)
            await _loaded(page)
            await page.evaluate("falconReplay.pause(); viewer.animator.seek(0.5); 1")
            await page.pump(0.3)
            info = await page.evaluate(
                "({legend: document.getElementById('fr-legend').textContent,"
                " runs: document.getElementById('fr-runs').textContent,"
                " probe: Object.keys(viewer.scene_tree.find(['meshcat', 'robot']).children)"
                ".indexOf('probe') >= 0})")
            return info, await page.screenshot(), page.errors

        info, png, errors = run(url, script)
    finally:
        shutdown(vis)
    assert errors == []
    assert "TRUS probe" in info["legend"] and info["probe"] and "robot: a" in info["runs"]
    assert _orange(_image(png)).sum() > 200

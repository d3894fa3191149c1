"""The replay page in real headless Chromium: loads without console errors, two animation
frames show the robot, differ from each other and are not blank."""

import io
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.model import home_position
from falcon_twin.replay import write_html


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

"""The live view (falcon_twin.replay.live) with a real meshcat server on loopback: a short
ellipse run on the simulator watched by real headless Chromium (the robot moves in the page, no
console errors), the server bound to 127.0.0.1 and gone afterwards (also after SIGTERM), and the
hook leaves the run's records unchanged (control.run and the guidance loop)."""

import io
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time

import matplotlib.image as mpimg
import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.backends.sim import SimBackend
from falcon_twin.control import (
    HapticController,
    SafetyConfig,
    SafetyLayer,
    default_fixture,
    run,
    thesis_ellipse,
    with_lead_in,
)
from falcon_twin.experiments.common import quadrature_encoders
from falcon_twin.experiments.ellipse import LEAD_IN
from falcon_twin.replay.live import LiveView

DURATION = 0.3  # s of backend time per run (paced to the wall clock with the view)


def _controller(params, dt=1e-3):
    """The ellipse experiment's PID force controller (experiments/ellipse.py run_case)."""
    traj = with_lead_in(thesis_ellipse(params, periods=1.0), None, LEAD_IN)
    safety = SafetyLayer(params, SafetyConfig(fixture=default_fixture(params)))
    return HapticController(params, dt, traj, kp=200.0, kd=20.0, ki=2000.0, force_limit=10.0,
                            safety=safety)


def _ellipse_run(params, on_period=None):
    params = quadrature_encoders(params)  # as the ellipse experiment runs it
    with SimBackend(params, control_period=1e-3) as robot:
        return run(robot, _controller(params), DURATION, on_period=on_period)


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of the sockets listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.rsplit(":", 1)
                if state == "0A" and int(p, 16) == port:
                    found.append(addr)
    return found


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_hook_leaves_the_run_unchanged():
    params = FalconParams.preset("original")
    plain = _ellipse_run(params)
    with LiveView(stream=io.StringIO()) as live:
        live.begin(params, "hook")
        watched = _ellipse_run(params, on_period=live.update)
        frames = live.frames
    assert frames >= 2  # the hook ran and drew
    assert plain.data.keys() == watched.data.keys()
    for key in plain.data:
        np.testing.assert_array_equal(plain[key], watched[key], err_msg=key)
    assert watched.stopped_at is None  # the whole run, no e-stop
    # paced to the wall clock: a lower bound only (sleeping guarantees it, load cannot break it)
    assert watched.wall_time >= 0.9 * DURATION


def test_guidance_hook_leaves_the_run_unchanged():
    from falcon_twin.experiments.guidance import template_center
    from falcon_twin.guidance.operator import SimulatedOperator
    from falcon_twin.guidance.plan import twelve_core
    from falcon_twin.guidance.run import make_controller, run_plan

    params = FalconParams.preset("original")
    plan = twelve_core(template_center(params)).subset(2)

    def once(on_period=None):
        with SimBackend(params, encoder="quadrature") as robot:
            ctrl = make_controller(params, robot.control_period, plan, "guidance")
            hand = SimulatedOperator(plan.positions, np.random.default_rng(0))
            return run_plan(robot, ctrl, plan, operator=hand, max_duration=DURATION,
                            on_period=on_period)

    plain = once()
    with LiveView(stream=io.StringIO()) as live:
        live.begin(params, "guidance", targets=plan.positions)
        watched = once(live.update)
        assert live.frames >= 2
    for key in plain.data:
        np.testing.assert_array_equal(plain.data[key], watched.data[key], err_msg=key)


def test_server_on_loopback_and_gone_after_close():
    out = io.StringIO()
    live = LiveView(FalconParams.preset("original"), stream=out)
    with live:
        pid = live.server_pid
        port = int(live.url.rsplit(":", 1)[1].split("/")[0])
        assert live.url.startswith("http://127.0.0.1:")
        assert live.url in out.getvalue()  # the URL is printed at start
        assert _listening(port) == ["0100007F"]  # 127.0.0.1 only, not 0.0.0.0 nor [::]
    assert not _alive(pid)
    assert _listening(port) == []


def test_sigterm_stops_the_server(tmp_path):
    script = textwrap.dedent("""
        import sys, time
        from falcon_twin import FalconParams
        from falcon_twin.replay.live import LiveView
        with LiveView(FalconParams.preset("original"), stream=sys.stderr) as live:
            print(live.server_pid, flush=True)
            while True:
                time.sleep(0.05)
    """)
    err = tmp_path / "stderr.txt"
    with open(err, "w") as f:
        proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                                stderr=f, text=True)
    try:
        line = proc.stdout.readline()
        assert line.strip().isdigit(), err.read_text()
        pid = int(line)
        assert _alive(pid)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not _alive(pid)


def _image(png: bytes) -> np.ndarray:
    return mpimg.imread(io.BytesIO(png), format="png")[..., :3]


# position and quaternion of a robot body's node in the page (the world frame: meshcat's root
# turns it to three.js's y up above "meshcat"), null until the scene has the body's geometry
# (walks the tree: viewer.scene_tree.find would create missing nodes)
_POSE = """(function () {
  if (typeof viewer === "undefined") return null;
  var n = viewer.scene_tree;
  for (const k of ["meshcat", "robot", "{body}"]) {
    n = n.children[k];
    if (n === undefined) return null;
  }
  if (Object.keys(n.children).length === 0) return null;
  var o = n.object;
  return [o.position.x, o.position.y, o.position.z,
          o.quaternion.w, o.quaternion.x, o.quaternion.y, o.quaternion.z];
})()"""
_HUD = ('[document.getElementById("fl-run").textContent, '
        'document.getElementById("fl-time").textContent]')
PAGE_DEADLINE = 60.0  # s of wall time a loaded machine's browser gets to catch up


def _shown_time(text) -> float | None:
    """The backend time in the HUD's "t = 0.250 s (backend time); ..." (None before one)."""
    head = (text or "").partition(" s (backend time)")[0]
    try:
        return float(head.removeprefix("t = "))
    except ValueError:
        return None
ROD_RGB = np.array([0.85, 0.55, 0.15])  # falcon_twin.model.mjcf rods


def test_live_page_in_headless_chromium(tmp_path):
    if shutil.which("chromium") is None:
        pytest.fail("Debian's chromium is not installed (make test installs it through "
                    "scripts/system-deps.sh)")
    from cdp_browser import run as browse

    params = FalconParams.preset("original")
    result = {}
    live = LiveView(stream=io.StringIO())
    live.open()
    live.begin(params, "ellipse PID")
    pid = live.server_pid
    try:
        def hook(state, telemetry=None):
            result["last"] = (state, telemetry)
            return live.update(state, telemetry)

        def control():
            result["log"] = _ellipse_run(params, on_period=hook)

        async def script(page):
            # the page connects, then the server sends the scene: wait for it (a loaded
            # machine's Chromium may take many seconds), with a deadline that says so
            deadline = time.monotonic() + PAGE_DEADLINE
            while await page.evaluate(_POSE.replace("{body}", "crank1")) is None:
                if time.monotonic() > deadline:
                    raise AssertionError(f"the live page had no robot after {PAGE_DEADLINE} s")
                await page.pump(0.05)
            await page.pump(0.5)
            before = {b: await page.evaluate(_POSE.replace("{body}", b))
                      for b in ("crank1", "platform")}
            hud0 = await page.evaluate(_HUD)
            shot0 = await page.screenshot()
            worker = threading.Thread(target=control)
            worker.start()
            while worker.is_alive():
                await page.pump(0.05)
            worker.join()
            # The run's last periods may be pending (at most fps draws per wall second; close
            # draws the pending one): one more update with the last period, 1/fps later, draws
            # it. Then wait until the page shows it: under load the browser lags the server by
            # more than any fixed pause (a 0.5 s pause failed with two copies of this test).
            await page.pump(1.0 / live.fps + 0.01)
            assert live.update(*result["last"])
            t_end = float(result["last"][0].time)
            deadline = time.monotonic() + PAGE_DEADLINE
            pose = None
            while True:
                shown = _shown_time((await page.evaluate(_HUD))[1])
                now = await page.evaluate(_POSE.replace("{body}", "platform"))
                if shown is not None and abs(shown - t_end) < 0.006 and now == pose:
                    break  # the last period's clock, and its pose applied
                if time.monotonic() > deadline:
                    break  # the assertions below say what the page showed
                pose = now
                await page.pump(0.2)
            after = {b: await page.evaluate(_POSE.replace("{body}", b))
                     for b in ("crank1", "platform")}
            hud1 = await page.evaluate(_HUD)
            shot1 = await page.screenshot()
            return before, after, (hud0, hud1), shot0, shot1, page.errors

        before, after, hud, shot0, shot1, errors = browse(live.url, script)
    finally:
        live.close()
    assert not _alive(pid)  # the server is gone
    assert errors == []
    assert "log" in result and len(result["log"]["time"]) == int(round(DURATION / 1e-3))
    for body in ("crank1", "platform"):
        assert before[body] is not None and after[body] is not None
        assert np.max(np.abs(np.subtract(before[body], after[body]))) > 1e-4, body
    # the page's platform is where the simulator's platform ended
    end = result["log"]["platform_xyz"][-1]
    np.testing.assert_allclose(after["platform"][:3], end, atol=2e-3)
    # the run's label, then the backend clock at the run's end and where the robot is drawn
    assert hud[0][0] == hud[1][0] == "ellipse PID"
    t_end = float(result["log"]["time"][-1])
    shown, _, where = hud[1][1].partition(" s (backend time); robot at ")
    assert where == "the plant's true position"
    # the page shows the run's last period (the HUD prints the time to 0.01 s)
    assert float(shown.removeprefix("t = ")) == pytest.approx(t_end, abs=0.006)
    assert hud[0][1] != hud[1][1]
    a, b = _image(shot0), _image(shot1)
    for img in (a, b):
        assert img.std() > 0.02  # not blank
        assert (np.linalg.norm(img - ROD_RGB, axis=-1) < 0.12).sum() > 200  # the rods drawn
    assert (np.abs(a - b).max(axis=-1) > 0.1).sum() > 50  # the picture changed
    (tmp_path / "before.png").write_bytes(shot0)
    (tmp_path / "after.png").write_bytes(shot1)
    print(tmp_path)


def test_update_before_begin_raises():
    with LiveView(stream=io.StringIO()) as live:
        with SimBackend(FalconParams.preset("original")) as robot:
            state = robot.home()
        with pytest.raises(RuntimeError, match="begin"):
            live.update(state, {})


@pytest.mark.parametrize("kwargs", [{"fps": 0}, {"speed": -1}, {"port": 70000}])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        LiveView(**kwargs)



def test_hook_leaves_a_cosimulated_run_unchanged():
    """The firmware under simavr in lockstep with the plant (HilBackend), the run paced to the
    wall clock by the view: the same records as unpaced and unwatched."""
    from falcon_twin.backends.hil import build_cosim
    from falcon_twin.experiments.ellipse import default_cases, run_case

    build_cosim()
    params = FalconParams.preset("original")
    case = default_cases(("original",))[2]  # PID, quadrature encoders

    def once(on_period=None):
        log, m = run_case(case, params, backend="hil", control_period=2e-3, periods=0.02,
                          on_period=on_period)
        assert m["status"] == "ok", m
        return log

    plain = once()
    with LiveView(stream=io.StringIO()) as live:
        live.begin(params, "hil")
        watched = once(live.update)
        assert live.frames >= 10
    assert plain.data.keys() == watched.data.keys()
    for key in plain.data:
        np.testing.assert_array_equal(plain[key], watched[key], err_msg=key)
    assert watched.wall_time >= 0.9 * (watched["time"][-1] - watched["time"][0])  # paced


def test_guidance_command_with_live(tmp_path):
    """`falcon-twin guidance --live` prints the page's URL, runs, and leaves no server."""
    cli = "import sys; from falcon_twin.cli import main; sys.exit(main())"
    proc = subprocess.Popen(
        [sys.executable, "-c", cli, "guidance", "--robot", "original", "--mode", "guidance",
         "--targets", "1", "--live", "--no-run-logs", "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err[-2000:]
    assert "live view: http://127.0.0.1:" in err
    assert "live view: original / guidance (sim)" in err
    assert "original   guidance" in out  # the report
    # other tests' servers may be running; none may be this command's (--parent <its pid>)
    mine = f"--parent\0{proc.pid}\0"
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    cmdline = f.read().decode("utf-8", "replace")
            except OSError:
                continue
            assert mine not in cmdline, f"server {pid} left running: {cmdline!r}"

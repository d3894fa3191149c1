"""Live view: the running robot streamed to a meshcat page as a run happens.

:class:`LiveView` starts a meshcat server listening on ``127.0.0.1`` only unless told
otherwise (:mod:`falcon_twin.replay.server`: meshcat's own listens on every interface),
builds the robot's scene once from the compiled :class:`mujoco.MjModel`
(:func:`falcon_twin.replay.scene.add_model`) and poses it once per control period from the
:class:`~falcon_twin.backends.base.State` and the controller's telemetry
(:meth:`LiveView.update`: the ``on_period`` hook of :func:`falcon_twin.control.run` and
:func:`falcon_twin.guidance.run.run_plan`):

- ``/robot``: the model at the plant's true platform position where the backend reports one
  (simulator, co-simulation), else at the controller's estimate (``x_est`` telemetry, or the
  forward geometry of the measured angles); the whole pose from the inverse geometry
  (eqs 8-13, ERRATA E1-E3) mapped onto the model's joints
  (:func:`falcon_twin.model.qpos_from_angles`);
- ``/reference`` (red ball) and ``/reference_path`` (red line): the reference point
  (``x_ref``, or the guidance ``target``) and where it went;
- ``/estimate`` (green ball): the controller's estimate;
- ``/path`` (blue line): the platform's path (truth where known, else the estimate);
- ``/targets`` (orange balls): a plan's targets, when :meth:`LiveView.begin` is given them.

The page is updated at most ``fps`` times per wall-clock second (the periods in between are
skipped, the last one is drawn when the run ends), and with ``speed`` > 0 the run is paced to
the wall clock: :meth:`LiveView.update` sleeps while the backend's time is ahead of the wall
clock (simulator and co-simulation run faster than real time), so the person watching sees
the motion at its real speed. The view only reads the state and the telemetry: the run's
records are the same with and without it.

The server process is stopped by :meth:`LiveView.close` (also on ``with`` exit, at
interpreter exit and, while the view is open in the main thread, on SIGTERM, which then
raises ``SystemExit(143)`` in the run so that the backends close too); it also exits by
itself when the process that started it is gone (:mod:`falcon_twin.replay.server`).
"""

from __future__ import annotations

import atexit
import contextlib
import io
import json
import signal
import sys
import threading
import time
import warnings
from pathlib import Path

import mujoco
import numpy as np

from falcon_twin import kinematics
from falcon_twin.model import compile_model, qpos_from_angles
from falcon_twin.replay import server
from falcon_twin.replay.server import DEFAULT_HOST
from falcon_twin.workspace import home_position

# meshcat, zmq, umsgpack and replay.scene (which imports meshcat) are imported in the methods
# that draw: the viewer's libraries are heavy and a run without a view never needs them.

__all__ = ["LiveView", "optional", "DEFAULT_HOST", "DEFAULT_FPS"]

DEFAULT_FPS = 30.0
FOV = 40.0  # deg, vertical field of view of the camera
ROBOT_FRACTION = 0.6  # of the frame's height the robot fills at the start
_VIEW = (0.62, -0.62, 0.48)  # camera direction from the robot's centre (world, z up)
REFERENCE_COLOR = 0xD02020
ESTIMATE_COLOR = 0x00A8B8
PATH_COLOR = 0x2060C0
TARGET_COLOR = 0x111111
_TRAIL_CHUNK = 256  # points per path segment object (older segments are not re-sent)
_REPLY_TIMEOUT_MS = 5000  # the server must answer a command within this


class LiveView:
    """The live meshcat page of a run (see the module docstring); a context manager.

    Parameters
    ----------
    params : the robot to draw at :meth:`open` (optional: :meth:`begin` sets it per run).
    host : address the web server listens on (default 127.0.0.1, this machine only).
    port : web port (default: the first free one from 7000).
    fps : most page updates per wall-clock second.
    speed : backend seconds per wall-clock second the run is paced to (0: not paced).
    stream : where the URL and the run labels are printed (default ``sys.stderr``).
    """

    def __init__(self, params=None, *, host: str = DEFAULT_HOST, port: int | None = None,
                 fps: float = DEFAULT_FPS, speed: float = 1.0, stream=None) -> None:
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        if not speed >= 0:
            raise ValueError(f"speed must be zero (not paced) or positive, got {speed!r}")
        if port is not None and not 0 < int(port) < 65536:
            raise ValueError(f"port must be in 1..65535, got {port!r}")
        self.host, self.port, self.fps, self.speed = host, port, float(fps), float(speed)
        self.stream = stream
        self._params = params
        self.vis = None
        self.url: str | None = None
        self.frames = 0  # page updates drawn since open
        self._proc = None
        self._dealer = None
        self._old_sigterm = None
        self._atexit = False
        self._model = None
        self._key = None
        self._bodies: list[int] = []
        self._paths: list[str] = []
        self._broken = False
        self._reset_run()

    # -- lifecycle ------------------------------------------------------------------------
    def open(self) -> LiveView:
        """Starts the server, connects to it, builds the scene and prints the URL."""
        if self.vis is not None:
            return self
        import meshcat
        import zmq

        self._proc, zmq_url, self.url = server.start(self.host, self.port)
        atexit.register(self.close)
        self._atexit = True
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
                self.vis = meshcat.Visualizer(zmq_url=zmq_url)
            self._dealer = self.vis.window.context.socket(zmq.DEALER)
            self._dealer.connect(zmq_url)
            for sock in (self.vis.window.zmq_socket, self._dealer):
                sock.setsockopt(zmq.RCVTIMEO, _REPLY_TIMEOUT_MS)
                sock.setsockopt(zmq.SNDTIMEO, _REPLY_TIMEOUT_MS)
                sock.setsockopt(zmq.LINGER, 0)
            self._scene()
            print(f"live view: {self.url}", file=self._out(), flush=True)
            if self._params is not None:
                self.begin(self._params)
        except BaseException:
            self.close()
            raise
        if threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
                self._old_sigterm = signal.signal(signal.SIGTERM, _sigterm)
        return self

    def close(self) -> None:
        """Draws the last pending period, stops the server; safe to call twice."""
        if self.vis is not None and not self._broken:
            with contextlib.suppress(Exception):
                self._flush()
        if self.vis is not None:
            with contextlib.suppress(Exception):
                self.vis.window.zmq_socket.close(linger=0)
            self.vis = None
        if self._dealer is not None:
            self._dealer.close(linger=0)
            self._dealer = None
        proc, self._proc = self._proc, None
        if proc is not None:
            server.stop(proc)
        if self._old_sigterm is not None:
            with contextlib.suppress(ValueError):  # not in the main thread any more
                if signal.getsignal(signal.SIGTERM) is _sigterm:
                    signal.signal(signal.SIGTERM, self._old_sigterm)
            self._old_sigterm = None
        if self._atexit:
            atexit.unregister(self.close)
            self._atexit = False

    def __enter__(self) -> LiveView:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def server_pid(self) -> int | None:
        """Process id of the meshcat server (None when not running)."""
        return None if self._proc is None else self._proc.pid

    # -- runs -----------------------------------------------------------------------------
    def begin(self, params, label: str = "", *, probe: bool = False, targets=None) -> None:
        """Starts a run: draws the last period of the previous one, (re)builds the robot when
        its geometry differs from the one drawn, clears the paths, draws ``targets``
        ``(k, 3)`` m, and restarts the pacing clock at the run's first period."""
        self._require()
        self._flush()
        from falcon_twin.replay.scene import add_model, body_path

        model = compile_model(params, probe=probe)
        key = _geometry_key(model)
        first = self._key is None
        self._model, self._params = model, params
        if first or not all(
                np.array_equal(a, b) for a, b in zip(key, self._key, strict=True)):
            self.vis["robot"].delete()
            bodies = add_model(self.vis["robot"], model)
            self._bodies = [b for b in bodies if b != 0]
            self._paths = [body_path(model, b) for b in self._bodies]
            self._key = key
            if first:  # later robots keep the camera the person may have moved
                self._frame(model)
        self._reset_run()
        for name in ("path", "reference_path", "targets"):
            self.vis[name].delete()
        for name in ("reference", "estimate"):
            self.vis[name].set_property("visible", False)

        self._send(self._pose(home_position(params)))  # until the first period arrives
        n_targets = 0
        if targets is not None:
            import meshcat.geometry as mg
            import meshcat.transformations as mtf

            for k, p in enumerate(np.atleast_2d(np.asarray(targets, dtype=float))):
                node = self.vis["targets"][f"t{k}"]
                node.set_object(mg.Sphere(0.0012), _on_top(TARGET_COLOR, 0.8))
                node.set_transform(mtf.translation_matrix(p))
                n_targets = k + 1
        # the page's run label: the name of an empty node (meshcat lower-cases property keys)
        self.vis["status"].set_property("name", json.dumps({"label": label,
                                                            "targets": n_targets}))
        if label:
            print(f"live view: {label}", file=self._out(), flush=True)

    def update(self, state, telemetry=None) -> bool:
        """One control period: paces the run to the wall clock and, when the last page
        update is at least ``1/fps`` wall seconds old, draws this period. Returns True when
        it drew. Never changes ``state`` or ``telemetry``."""
        if self.vis is None or self._broken:
            return False
        if self._model is None:
            raise RuntimeError("LiveView.update before begin(params): no robot to draw")
        now = time.monotonic()
        if self._anchor is None:
            self._anchor = (float(state.time), now)
        elif self.speed > 0:
            t0, w0 = self._anchor
            ahead = (float(state.time) - t0) / self.speed - (now - w0)
            if ahead > 0.002:
                time.sleep(ahead)
                now = time.monotonic()
            elif ahead < -0.25:  # the run fell behind (slow backend): re-anchor, don't race
                self._anchor = (float(state.time), now)
        if self._last_draw is not None and now - self._last_draw < 1.0 / self.fps:
            self._pending = _snapshot(state, telemetry)
            return False
        self._pending = None
        self._last_draw = now  # the schedule counts from the draw's start: fps is kept
        self._draw(_snapshot(state, telemetry))
        return not self._broken

    # -- internals ------------------------------------------------------------------------
    def _out(self):
        return sys.stderr if self.stream is None else self.stream

    def _require(self) -> None:
        if self.vis is None:
            raise RuntimeError("LiveView is not open: call open() or use 'with'")

    def _scene(self) -> None:
        import meshcat.geometry as mg

        vis = self.vis
        vis["/Grid"].set_property("visible", False)
        vis["/Axes"].set_property("visible", False)
        vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
        vis["/Background"].set_property("bottom_color", [0.85, 0.87, 0.9])
        vis["/Cameras/default/rotated/<object>"].set_property("fov", FOV)
        vis["reference"].set_object(mg.Sphere(0.0022), _on_top(REFERENCE_COLOR))
        vis["estimate"].set_object(mg.Sphere(0.0016), _on_top(ESTIMATE_COLOR))
        for name in ("reference", "estimate"):
            vis[name].set_property("visible", False)

        server.set_page(vis, _page())
        self.url = self.url.rstrip("/") + "/" + server.PAGE_PATH.rsplit("/", 1)[-1]

    def _frame(self, model) -> None:
        """Points the camera at the robot (at home) from :data:`_VIEW`, the robot about
        :data:`ROBOT_FRACTION` of the frame's height. meshcat's camera node is y up:
        ``(x, y, z)_camera = (x, z, -y)_world``; its parent is the orbit's centre."""
        import meshcat.transformations as mtf

        data = mujoco.MjData(model)
        data.qpos[:] = _home_qpos(model, self._params, home_position(self._params))
        mujoco.mj_kinematics(model, data)
        r = model.geom_rbound[:, None]
        pts = np.concatenate([data.geom_xpos - r, data.geom_xpos + r])
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        half = 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0)))
        d = np.asarray(_VIEW) / np.linalg.norm(_VIEW)
        dist = half + half / (ROBOT_FRACTION * np.tan(np.radians(FOV) / 2.0))
        w = d * dist
        self.vis["/Cameras/default"].set_transform(mtf.translation_matrix(centre))
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(w[0]), float(w[2]), float(-w[1])])

    def _reset_run(self) -> None:
        self._anchor = None
        self._last_draw = None
        self._pending = None
        self._xyz_guess = None
        self._trail = {"path": [], "reference_path": []}
        self._chunk = {"path": 0, "reference_path": 0}
        self._shown: set[str] = set()

    def _flush(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None and self._model is not None:
            self._draw(pending)

    def _platform(self, snap) -> np.ndarray | None:
        """Where to draw the platform: the truth, else the estimate, else FK of theta1."""
        if snap["truth"] is not None:
            return snap["truth"]
        if snap["estimate"] is not None:
            return snap["estimate"]

        guess = self._xyz_guess if self._xyz_guess is not None else kinematics.default_guess(
            self._params)
        fk = kinematics.forward(self._params, snap["theta1"], guess, max_iter=20)
        return np.asarray(fk.xyz, dtype=float) if bool(fk.converged) else None

    def _draw(self, snap) -> None:
        import meshcat.commands as mc
        import meshcat.transformations as mtf
        import zmq

        # the page's clock: an empty node's position (t, truth?, 1) (the server keeps only the
        # last transform of a node, but every property ever set)
        cmds = [mc.SetTransform(mtf.translation_matrix(
            [snap["time"], 1.0 if snap["truth"] is not None else 0.0, 1.0]),
            self.vis["status"].path)]
        xyz = self._platform(snap)
        pose = self._pose(xyz)
        if pose:
            self._xyz_guess = xyz
            cmds += pose + self._trail_add("path", xyz, PATH_COLOR, 2.0)
        for name, p in (("reference", snap["reference"]), ("estimate", snap["estimate"])):
            if p is not None and np.all(np.isfinite(p)):
                node = self.vis[name]
                cmds.append(mc.SetTransform(mtf.translation_matrix(p), node.path))
                if name not in self._shown:
                    cmds.append(mc.SetProperty("visible", True, node.path))
                    self._shown.add(name)
                if name == "reference":
                    cmds += self._trail_add("reference_path", p, REFERENCE_COLOR, 3.0)
        try:
            self._send(cmds)
            self.frames += 1
        except zmq.ZMQError as exc:  # the server stopped answering: the run goes on unwatched
            self._broken = True
            warnings.warn(f"live view stopped: the meshcat server did not answer ({exc})",
                          RuntimeWarning, stacklevel=3)

    def _pose(self, xyz) -> list:
        """``set_transform`` commands of the robot's bodies with the platform at ``xyz``
        (inverse geometry, :func:`falcon_twin.model.qpos_from_angles`, ``mj_kinematics``);
        empty where ``xyz`` is None or out of reach."""
        import meshcat.commands as mc

        from falcon_twin.replay.scene import body_transforms

        if xyz is None or not np.all(np.isfinite(xyz)):
            return []
        ik = kinematics.inverse(self._params, xyz)
        if not all(np.all(np.isfinite(a)) for a in (ik.theta1, ik.theta2, ik.theta3)):
            return []
        qpos = qpos_from_angles(self._model, xyz, ik.theta1, ik.theta2, ik.theta3)
        T = body_transforms(self._model, qpos, self._bodies)[0]  # (bodies, 4, 4)
        robot = self.vis["robot"]
        return [mc.SetTransform(Tb, robot[path].path)
                for path, Tb in zip(self._paths, T, strict=True)]

    def _send(self, cmds) -> None:
        """Sends meshcat commands pipelined (all, then all the replies: one round trip to
        the server instead of one per command) on a DEALER socket of the server's REP."""
        import umsgpack

        sock = self._dealer
        for c in cmds:
            d = c.lower()
            sock.send_multipart([b"", d["type"].encode(), d["path"].encode(),
                                 umsgpack.packb(d)])
        for _ in cmds:
            reply = sock.recv_multipart()
            if reply[-1] != b"ok":
                raise RuntimeError(f"the meshcat server refused a command: {reply[-1][:200]!r}")

    def _trail_add(self, name: str, p: np.ndarray, color: int, width: float) -> list:
        import meshcat.commands as mc
        import meshcat.geometry as mg

        pts = self._trail[name]
        pts.append(np.asarray(p, dtype=np.float32))
        cmds = []
        if len(pts) >= 2:
            line = mg.Line(mg.PointsGeometry(np.stack(pts).T),
                           mg.LineBasicMaterial(color=color, linewidth=width))
            cmds.append(mc.SetObject(line, path=self.vis[name][f"s{self._chunk[name]}"].path))
        if len(pts) >= _TRAIL_CHUNK:  # freeze this segment, start the next at its last point
            self._chunk[name] += 1
            self._trail[name] = [pts[-1]]
        return cmds


def _on_top(color: int, opacity: float = 0.95):
    """Drawn over the robot (no depth test): the reference sits inside the platform."""
    import meshcat.geometry as mg

    return mg.MeshLambertMaterial(color=color, opacity=opacity, transparent=True,
                                  depthWrite=False, depthTest=False)


def _home_qpos(model, params, xyz) -> np.ndarray:
    ik = kinematics.inverse(params, xyz)
    return qpos_from_angles(model, xyz, ik.theta1, ik.theta2, ik.theta3)[0]


_HUD = """
<div id="falcon-live">
  <div><b>falcon-twin live</b> <span id="fl-run">waiting for a run</span></div>
  <div id="fl-time">&nbsp;</div>
  <div class="fl-key"><span style="background:#{ref:06x}"></span>reference
    <span style="background:#{est:06x}"></span>estimate (encoders)
    <span class="fl-line" style="background:#{path:06x}"></span>platform path
    <span id="fl-targets" style="display:none"><span style="background:#{tgt:06x}"></span
    >targets</span></div>
</div>
<style>
  #falcon-live {{ position: absolute; left: 8px; top: 8px; padding: 6px 10px;
    font: 13px/1.5 sans-serif; color: #222; background: rgba(255, 255, 255, 0.85);
    border-radius: 4px; pointer-events: none; }}
  #falcon-live .fl-key span {{ display: inline-block; width: 10px; height: 10px;
    border-radius: 5px; margin: 0 4px 0 8px; vertical-align: middle; }}
  #falcon-live .fl-key span.fl-line {{ width: 16px; height: 3px; border-radius: 0; }}
  #falcon-live .fl-key > span:first-child {{ margin-left: 0; }}
</style>
<script>
(function () {{
  function el(id) {{ return document.getElementById(id); }}
  function node(name) {{
    if (typeof viewer === "undefined") return null;
    var m = viewer.scene_tree.children["meshcat"];
    return m ? (m.children[name] || null) : null;
  }}
  setInterval(function () {{
    var s = node("status");
    if (!s) return;
    var u = {{}};
    try {{ u = JSON.parse(s.object.name); }} catch (e) {{ return; }}
    if (u.label !== undefined) el("fl-run").textContent = u.label;
    el("fl-targets").style.display = u.targets ? "inline" : "none";
    var p = s.object.position;
    if (p.z > 0.5)
      el("fl-time").textContent = "t = " + p.x.toFixed(2) + " s (backend time); robot at " +
        (p.y > 0.5 ? "the plant's true position" : "the encoders' estimate");
  }}, 100);
}})();
</script>
"""


def _page() -> str:
    """meshcat's viewer page (it connects to the server's websocket) with the live view's
    run label, clock and legend on top."""
    from meshcat.servers.zmqserver import VIEWER_HTML, VIEWER_ROOT

    html = (Path(VIEWER_ROOT) / VIEWER_HTML).read_text(encoding="utf-8")
    hud = _HUD.format(ref=REFERENCE_COLOR, est=ESTIMATE_COLOR, path=PATH_COLOR,
                      tgt=TARGET_COLOR)
    html = html.replace("<head>", '<head><link rel="icon" href="data:,">', 1)  # no favicon 404
    return html.replace("</body>", hud + "</body>", 1)


def optional(enabled: bool, **kwargs):
    """A :class:`LiveView` (``kwargs`` to its constructor; opened by ``with``) when
    ``enabled``, else a null context yielding None: ``with optional(args.live) as live:``."""
    return LiveView(**kwargs) if enabled else contextlib.nullcontext()


def _snapshot(state, telemetry) -> dict:
    """Copies of what is drawn (the controller may change its telemetry arrays in place)."""
    tel = telemetry or {}
    ref = tel.get("x_ref", tel.get("target"))
    est = tel.get("x_est")
    return {
        "time": float(state.time),
        "theta1": np.array(state.theta1, dtype=float),
        "truth": None if state.platform_xyz is None else np.array(state.platform_xyz,
                                                                    dtype=float),
        "reference": None if ref is None else np.array(ref, dtype=float).reshape(3),
        "estimate": None if est is None else np.array(est, dtype=float).reshape(3),
    }


def _geometry_key(model) -> tuple:
    return (model.geom_type, model.geom_size, model.geom_pos, model.geom_quat, model.geom_rgba,
            model.geom_bodyid, model.body_pos, model.body_quat, model.body_parentid)


def _sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)

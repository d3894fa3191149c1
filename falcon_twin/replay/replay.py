"""Replay run logs in meshcat: the robot animated from a log, a second log as a ghost.

``build(logs)`` returns a :class:`meshcat.Visualizer` (it starts meshcat's own local server
process) holding

- ``/robot``: the model of the first log (geometry from its compiled MjModel), animated;
- ``/ghost``: the model of the second log, translucent, animated on the same clock;
- ``/reference``: the first log's reference path (a line), ``/path``: its platform path.

The animation runs at the log's own speed (``fps`` frames per second of log time) with
meshcat's play / pause / reset buttons and time scrubber (Animations folder of its GUI).
``write_html(logs, path)`` saves a self-contained page (meshcat's ``static_html``).

Which angles are shown: the simulator's true actuated angles where the log has them,
otherwise the angles measured by the encoders.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as mtf
import numpy as np

from falcon_twin.logs import RunLog
from falcon_twin.model import compile_model
from falcon_twin.replay.pose import poses_from_theta1
from falcon_twin.replay.scene import add_model, body_path, body_transforms

__all__ = ["build", "write_html", "shutdown", "frame_times", "log_angles", "GHOST_OPACITY"]

GHOST_OPACITY = 0.35
_CAMERA = (0.26, 0.16, 0.30)  # m, three.js frame of meshcat's camera node (y up)


def log_angles(log: RunLog) -> np.ndarray:
    """Actuated angles ``(N, 3)`` rad to draw: true where logged (simulator), else measured."""
    true = log.theta1_true
    return np.where(np.isfinite(true), true, log.theta1)


def frame_times(log: RunLog, fps: float) -> np.ndarray:
    """Log times of the animation frames, ``fps`` per second of log time, both ends included."""
    if not fps > 0:
        raise ValueError(f"fps must be positive, got {fps!r}")
    t = log.time
    if len(t) == 0:
        raise ValueError(f"run log {log.path} has no rows to replay")
    n = int(np.floor((t[-1] - t[0]) * fps + 1e-9)) + 1
    return t[0] + np.arange(n) / fps


def _sample(log: RunLog, times: np.ndarray) -> np.ndarray:
    th = log_angles(log)
    t = log.time
    return np.stack([np.interp(times, t, th[:, k]) for k in range(3)], axis=-1)


def _line(points: np.ndarray, color: int, width: float = 2.0) -> mg.Line:
    pts = points[np.all(np.isfinite(points), axis=1)]
    return mg.Line(mg.PointsGeometry(pts.T.astype(np.float32)),
                   mg.LineBasicMaterial(color=color, linewidth=width))


def build(logs: list[RunLog], *, fps: float = 30.0, probe: bool | None = None,
          ghost_opacity: float = GHOST_OPACITY, play: bool = True) -> meshcat.Visualizer:
    """The replay scene of one log, or two (the second as a ghost); see the module docstring.

    ``probe`` draws the TRUS probe (default: the log's ``probe`` metadata, else no probe).
    """
    if not 1 <= len(logs) <= 2:
        raise ValueError(f"replay takes one or two logs, got {len(logs)}")
    with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
        vis = meshcat.Visualizer()
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.85, 0.87, 0.9])
    vis["/Cameras/default/rotated/<object>"].set_property("position", list(_CAMERA))

    times = frame_times(logs[0], fps)
    anim = meshcat.animation.Animation(default_framerate=fps)
    for k, (log, root, opacity) in enumerate(
            zip(logs, ("robot", "ghost"), (1.0, ghost_opacity), strict=False)):
        with_probe = bool(log.meta.get("probe", False)) if probe is None else probe
        model = compile_model(log.params, probe=with_probe)
        bodies = add_model(vis[root], model, opacity=opacity)
        moving = [b for b in bodies if b != 0]
        t = times if k == 0 else log.time[0] + (times - times[0])
        frames = poses_from_theta1(model, log.params, _sample(log, t))
        T = body_transforms(model, frames.qpos, moving)
        for f in range(len(times)):
            with anim.at_frame(vis, f) as frame:
                for j, b in enumerate(moving):
                    frame[root][body_path(model, b)].set_transform(T[f, j])
        if k == 0:
            vis["path"].set_object(_line(frames.xyz, 0x2060C0))
            ref = log.reference
            if np.isfinite(ref).all(axis=1).any():
                vis["reference"].set_object(_line(ref, 0xD02020, 3.0))
    vis["/Cameras/default"].set_transform(mtf.translation_matrix([0.0, 0.0, 0.08]))
    vis.set_animation(anim, play=play, repetitions=1)
    return vis


# ``page.html#t=1.5`` opens the replay paused at 1.5 s of log time (after the scene loaded).
_SEEK_SCRIPT = """<script>
(function () {
  var m = /[#&]t=([0-9.eE+-]+)/.exec(window.location.hash);
  if (!m) return;
  var t = parseFloat(m[1]);
  var tries = 0;
  var timer = setInterval(function () {
    var a = viewer.animator;
    if ((a.actions.length > 0) || ++tries > 200) {
      clearInterval(timer);
      a.pause(); a.seek(t); a.display_progress(t);
      document.title = "replay ready t=" + t;
    }
  }, 25);
})();
</script>
"""


def shutdown(vis: meshcat.Visualizer) -> None:
    """Stops the meshcat server process a :func:`build` started."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()
    vis.window.zmq_socket.close(linger=0)


def write_html(logs: list[RunLog], path, **kwargs) -> Path:
    """Writes the self-contained replay page of ``logs`` to ``path``; returns the path."""
    path = Path(path)
    vis = build(logs, **kwargs)
    try:
        html = vis.static_html()
    finally:
        shutdown(vis)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html.replace("</body>", _SEEK_SCRIPT + "</body>", 1), encoding="utf-8")
    return path

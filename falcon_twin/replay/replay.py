"""Replay run logs in meshcat: the robot animated from a log, a second log as a ghost.

``build(logs)`` starts a meshcat server (:mod:`falcon_twin.replay.server`: its web server on
``host``, default ``127.0.0.1``) and returns a :class:`meshcat.Visualizer` holding

- ``/robot``: the model of the first log (geometry from its compiled MjModel), animated;
- ``/ghost``: the model of the second log, translucent, animated on the same clock;
- ``/reference``: the first log's reference path (a dark line); ``/path``: its platform path
  (the simulator's truth where logged, else the estimate), each vertex coloured by the tracking
  error ``|platform - reference|`` at that instant (:data:`ERROR_COLORS`, colour bar on the
  page; a plain blue line when the log has no reference);
- guidance runs (metadata ``targets``, ``regions``, ``perforations``, written by
  :mod:`falcon_twin.experiments.guidance`): ``/targets`` (black balls, the probe axis through
  each as a rod), ``/regions`` (translucent red: balls, boxes, a slab on the forbidden side of
  a half-space), ``/perforations`` (magenta balls, each appearing at its time). Older logs
  with ``targets_mm`` only show the targets without axes.

The page (:func:`page_overlay`, in the self-contained file of :func:`write_html` and on the
served ``replay.html``) adds: the log time and the run names (which one is the ghost), play /
pause, a speed control, camera buttons (default, front, side, top), the legend and the
colour bar of the tracking error in mm. ``page.html#t=1.5`` opens it paused at 1.5 s of log
time; pausing writes the current time into the address.

Camera: framed on the robot's workspace (the robot at its home pose, the paths and the
targets) so the robot fills about half the frame. Frames: meshcat's world is the robot base
frame (z up, as MuJoCo's gravity); its camera node is y-up, ``(x, y, z)_camera = (x, z, -y)``.

Which angles are shown: the simulator's true actuated angles where the log has them,
otherwise the angles measured by the encoders.
"""

from __future__ import annotations

import contextlib
import html as _html
import io
import json
import math
from pathlib import Path

import meshcat
import meshcat.geometry as mg
import meshcat.transformations as mtf
import mujoco
import numpy as np

from falcon_twin import kinematics
from falcon_twin.logs import RunLog
from falcon_twin.model import compile_model, poses_from_theta1
from falcon_twin.replay import server
from falcon_twin.replay.scene import add_model, body_path, body_transforms
from falcon_twin.workspace import home_position

__all__ = ["build", "write_html", "shutdown", "frame_times", "log_angles", "GHOST_OPACITY",
           "tracking_error", "error_colors", "ERROR_COLORS", "VIEWS", "page_url",
           "page_overlay", "scene_targets", "scene_regions", "scene_perforations"]

GHOST_OPACITY = 0.35
FOV = 40.0  # deg, vertical field of view of the camera
ROBOT_FRACTION = 0.6  # of the frame's height the workspace box fills at the default view
#: camera directions (from the workspace centre, world frame); buttons on the page
VIEWS = {
    "default": (0.62, -0.62, 0.48),
    "front": (0.0, -1.0, 0.0),
    "side": (1.0, 0.0, 0.0),
    "top": (0.0, 0.0, 1.0),
}
_VIEW_LABELS = {"default": ("3/4", "default view"), "front": ("Front", "from -y"),
                "side": ("Side", "from +x"), "top": ("Top", "from +z, along the probe axis"),
                "close": ("Close-up", "close-up of the path (and the targets)")}
#: colour map of the tracking error, low to high (blue, violet, red, dark red)
ERROR_COLORS = ("#2166ac", "#6a3d9a", "#d7301f", "#67000d")
REFERENCE_COLOR = "#222222"
PATH_COLOR = "#2060c0"  # the platform path when the log has no reference
TARGET_COLOR = "#111111"
REGION_COLOR = "#e31a1c"
REGION_OPACITY = 0.22
PERFORATION_COLOR = "#d01c8b"
_MAX_LINE_POINTS = 3000  # points of a path (longer logs are decimated)
CLOSE_MIN_HALF = 0.012  # m, the close-up spans at least twice this (camera outside the platform)
PATH_RADIUS = 0.0006  # m, the platform path's tube
REFERENCE_RADIUS = 0.0003  # m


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


def _platform(log: RunLog) -> np.ndarray:
    """``(N, 3)`` m: the true platform position where logged, else the logged estimate, else
    the forward geometry of the angles drawn (:func:`log_angles`; NaN where it fails)."""
    true = log.xyz_true
    xyz = np.where(np.isfinite(true), true, log.xyz_estimate)
    missing = ~np.all(np.isfinite(xyz), axis=1)
    th = log_angles(log)
    todo = missing & np.all(np.isfinite(th), axis=1)
    if todo.any():
        fk = kinematics.forward(log.params, th[todo], guess=home_position(log.params))
        xyz[todo] = np.where(fk.converged[:, None], fk.xyz, np.nan)
    return xyz


def tracking_error(log: RunLog) -> np.ndarray:
    """``(N,)`` m: ``|platform - reference|`` per row (NaN where either is missing)."""
    return np.linalg.norm(_platform(log) - log.reference, axis=1)


def _rgb(hex_color: str) -> np.ndarray:
    return np.array([int(hex_color[k:k + 2], 16) / 255.0 for k in (1, 3, 5)])


def _hex(hex_color: str) -> int:
    return int(hex_color[1:], 16)


def error_colors(error: np.ndarray, vmax: float) -> np.ndarray:
    """``(N, 3)`` RGB in [0, 1] of ``error`` on :data:`ERROR_COLORS` over ``[0, vmax]``
    (linear between the stops; NaN as the lowest colour)."""
    if not vmax > 0:
        raise ValueError(f"vmax must be positive, got {vmax!r}")
    stops = np.stack([_rgb(c) for c in ERROR_COLORS])
    u = np.clip(np.nan_to_num(np.asarray(error, dtype=float) / vmax, nan=0.0), 0.0, 1.0)
    x = np.linspace(0.0, 1.0, len(stops))
    return np.stack([np.interp(u, x, stops[:, k]) for k in range(3)], axis=-1)


def _nice_max(v: float) -> float:
    """The smallest of 1, 2, 2.5, 5 x 10^k at or above ``v``."""
    if not v > 0:
        return 1.0
    e = 10.0 ** math.floor(math.log10(v))
    return next(m * e for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * e >= v * (1 - 1e-9))


def _decimate(n: int) -> np.ndarray:
    step = max(1, int(math.ceil(n / _MAX_LINE_POINTS)))
    idx = np.arange(0, n, step)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)


def _line(points: np.ndarray, color: str, colors: np.ndarray | None = None) -> mg.Line:
    ok = np.all(np.isfinite(points), axis=1)
    pts = points[ok].T.astype(np.float32)
    # drawn over the robot (no depth test): the paths run inside the platform
    if colors is None:
        return mg.Line(mg.PointsGeometry(pts), mg.LineBasicMaterial(
            color=_hex(color), depthTest=False, transparent=True, opacity=0.9))
    return mg.Line(mg.PointsGeometry(pts, color=colors[ok].T.astype(np.float32)),
                   mg.LineBasicMaterial(vertexColors=True, depthTest=False, transparent=True,
                                        opacity=0.95))


def tube(points: np.ndarray, radius: float, sides: int = 6):
    """A tube of ``radius`` (m) along the polyline ``points`` ``(N, 3)``: vertices
    ``(N * sides, 3)`` and triangles ``(2 * sides * (N - 1), 3)`` (WebGL draws lines one pixel
    wide whatever their width, a tube keeps its thickness). Consecutive repeated points are
    kept (their rings coincide)."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 2:
        raise ValueError(f"points must have shape (N >= 2, 3), got {pts.shape}")
    tang = np.gradient(pts, axis=0)
    norm = np.linalg.norm(tang, axis=1, keepdims=True)
    tang = np.where(norm > 1e-12, tang / np.maximum(norm, 1e-300), [0.0, 0.0, 1.0])
    rings = np.empty((len(pts), sides, 3))
    ref = np.array([0.0, 0.0, 1.0])
    u = np.cross(tang[0], ref)
    for k in range(len(pts)):  # parallel transport of the ring's frame along the path
        u = u - (u @ tang[k]) * tang[k]
        if np.linalg.norm(u) < 1e-9:
            u = np.cross(tang[k], [1.0, 0.0, 0.0] if abs(tang[k][0]) < 0.9 else [0, 1.0, 0])
        u = u / np.linalg.norm(u)
        v = np.cross(tang[k], u)
        ang = 2 * np.pi * np.arange(sides) / sides
        rings[k] = pts[k] + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v)
    i = np.arange(len(pts) - 1)[:, None] * sides
    j = np.arange(sides)[None, :]
    a, b = i + j, i + (j + 1) % sides
    faces = np.concatenate([np.stack([a, b, a + sides], -1), np.stack([b, b + sides, a + sides],
                                                                        -1)], axis=1)
    return rings.reshape(-1, 3), faces.reshape(-1, 3)


def _set_tube(node, points: np.ndarray, radius: float, color: str,
              colors: np.ndarray | None = None) -> bool:
    """Draws the tube of the finite ``points`` at ``node``; False (nothing drawn) when fewer
    than two are finite."""
    if np.all(np.isfinite(points), axis=1).sum() < 2:
        return False
    node.set_object(*_tube_object(points, radius, color, colors))
    return True


def _tube_object(points: np.ndarray, radius: float, color: str,
                 colors: np.ndarray | None = None, sides: int = 6):
    ok = np.all(np.isfinite(points), axis=1)
    verts, faces = tube(points[ok], radius, sides)
    if colors is None:
        geom = mg.TriangularMeshGeometry(verts, faces)
        mat = mg.MeshLambertMaterial(color=_hex(color), opacity=0.9, transparent=True,
                                     depthWrite=False, depthTest=False)
    else:
        geom = mg.TriangularMeshGeometry(verts, faces, color=np.repeat(colors[ok], sides, 0))
        mat = mg.MeshLambertMaterial(vertexColors=True, opacity=0.95, transparent=True,
                                     depthWrite=False, depthTest=False)
    return geom, mat


def _solid(color: str, opacity: float = 1.0) -> mg.MeshLambertMaterial:
    return mg.MeshLambertMaterial(color=_hex(color), opacity=opacity,
                                  transparent=opacity < 1.0, depthWrite=opacity >= 1.0)


def _on_top(color: str, opacity: float = 0.95) -> mg.MeshLambertMaterial:
    """Drawn over the robot (no depth test): the targets sit inside the platform."""
    return mg.MeshLambertMaterial(color=_hex(color), opacity=opacity, transparent=True,
                                  depthWrite=False, depthTest=False)


def _align_z(direction) -> np.ndarray:
    """Rotation ``(4, 4)`` taking +z onto the unit ``direction``."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = float(np.linalg.norm(axis)), float(z @ d)
    if s < 1e-12:
        return np.eye(4) if c > 0 else mtf.rotation_matrix(np.pi, [1.0, 0.0, 0.0])
    return mtf.rotation_matrix(math.atan2(s, c), axis / s)


# -- what a guidance run log holds ----------------------------------------------------------
def scene_targets(meta: dict) -> tuple[list[str], np.ndarray, np.ndarray | None]:
    """``(names, positions (n, 3) m, axes (n, 3) or None)`` from a run log's metadata:
    ``targets`` (names, positions_mm, axes), else the older ``targets_mm`` (no axes)."""
    t = meta.get("targets")
    if isinstance(t, dict) and t.get("positions_mm"):
        pos = np.asarray(t["positions_mm"], dtype=float).reshape(-1, 3) * 1e-3
        axes = t.get("axes")
        axes = np.asarray(axes, dtype=float).reshape(-1, 3) if axes else None
        names = list(t.get("names") or [f"T{k + 1}" for k in range(len(pos))])
        return names, pos, axes
    if meta.get("targets_mm"):
        pos = np.asarray(meta["targets_mm"], dtype=float).reshape(-1, 3) * 1e-3
        return [f"T{k + 1}" for k in range(len(pos))], pos, None
    return [], np.zeros((0, 3)), None


def scene_regions(meta: dict) -> list[dict]:
    """The forbidden regions of a run log's metadata (``regions``: the guidance experiment's
    JSON in mm), as ``{"type": "sphere"|"box"|"halfspace", ...}`` in m."""
    out = []
    for r in meta.get("regions") or []:
        kind = str(r.get("type", "")).lower().replace("region", "")
        if kind == "sphere":
            out.append({"type": "sphere", "center": np.asarray(r["center_mm"]) * 1e-3,
                        "radius": float(r["radius_mm"]) * 1e-3})
        elif kind == "box":
            out.append({"type": "box", "low": np.asarray(r["low_mm"]) * 1e-3,
                        "high": np.asarray(r["high_mm"]) * 1e-3})
        elif kind == "halfspace":
            out.append({"type": "halfspace", "point": np.asarray(r["point_mm"]) * 1e-3,
                        "normal": np.asarray(r["normal_out"], dtype=float)})
    return out


def scene_perforations(meta: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(positions (k, 3) m, times (k,) s from the run's start)`` of the perforations."""
    p = meta.get("perforations")
    if not isinstance(p, dict) or not p.get("positions_mm"):
        return np.zeros((0, 3)), np.zeros(0)
    pos = np.asarray(p["positions_mm"], dtype=float).reshape(-1, 3) * 1e-3
    times = np.asarray(p.get("time_s") or [0.0] * len(pos), dtype=float)
    return pos, times


# -- the scene -------------------------------------------------------------------------------
def _workspace_points(model: mujoco.MjModel, qpos: np.ndarray, extra: np.ndarray):
    """Points ``(n, 3)`` m: the corners of the model's geoms' boxes at ``qpos`` and
    ``extra``."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    pts = [extra.reshape(-1, 3)]
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
    for g in range(model.ngeom):
        if int(model.geom_bodyid[g]) == 0 and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue
        c, h = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        R = data.geom_xmat[g].reshape(3, 3)
        pts.append(data.geom_xpos[g] + (c + signs * h) @ R.T)
    pts = np.concatenate(pts)
    return pts[np.all(np.isfinite(pts), axis=1)]


def _view(points: np.ndarray, direction, fraction: float, aspect: float = 1.5) -> dict:
    """The camera looking at the centre of the box around ``points`` ``(n, 3)`` from
    ``direction`` (world) at the distance where their picture is ``fraction`` of the frame's
    height (or of its width, ``aspect`` times the height, if that is the tighter):
    ``{"centre", "position"}``, world m."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 0.0, 1.0])
    if abs(d @ up) > 0.999:  # from the top: +y up on the screen
        up = np.array([0.0, 1.0, 0.0])
        d = d + np.array([0.0, -1e-4, 0.0])  # a hair off the pole for the orbit controls
    right = np.cross(d, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    rel = points - centre
    half_h = max(float(np.abs(rel @ up).max()), float(np.abs(rel @ right).max()) / aspect)
    depth = float((rel @ d).max())  # the box's near face is closer than its centre
    dist = depth + half_h / (fraction * math.tan(math.radians(FOV) / 2.0))
    return {"centre": centre.tolist(), "position": (centre + d * dist).tolist()}


def frame_home(model: mujoco.MjModel, log: RunLog, times: np.ndarray) -> np.ndarray:
    """The pose ``(nq,)`` of ``model`` at the first frame of ``log``."""
    return poses_from_theta1(model, log.params, _sample(log, times[:1])).qpos[0]


def _camera_views(points: np.ndarray, close: np.ndarray | None = None,
                  fraction: float = ROBOT_FRACTION) -> dict:
    """:data:`VIEWS` of ``points`` (the robot's, at :data:`ROBOT_FRACTION` of the frame) and,
    given ``close`` (points), a close-up of those from the default direction."""
    views = {name: _view(points, d, fraction) for name, d in VIEWS.items()}
    if close is not None:
        views["close"] = _view(close, VIEWS["default"], 0.35)
    return views


def _add_guidance(vis, meta: dict, times: np.ndarray, t0: float, anim) -> dict:
    """Draws the targets, regions and perforations of ``meta``; what was drawn, by kind."""
    drawn = {}
    names, pos, axes = scene_targets(meta)
    if len(pos):
        for k, p in enumerate(pos):
            node = vis["targets"][f"t{k}"]
            node["ball"].set_object(mg.Sphere(0.0014), _on_top(TARGET_COLOR))
            node.set_transform(mtf.translation_matrix(p))
            if axes is not None:  # the probe axis through the target: 24 mm behind, 8 ahead
                rod = node["axis"]
                rod.set_object(mg.Cylinder(0.032, 0.0004), _on_top(TARGET_COLOR, 0.7))
                rod.set_transform(_align_z(axes[k]) @ mtf.translation_matrix([0, 0, -0.008])
                                  @ mtf.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0]))
        drawn["targets"] = len(pos)
        drawn["axes"] = axes is not None
    regions = scene_regions(meta)
    mat = _solid(REGION_COLOR, REGION_OPACITY)
    for k, r in enumerate(regions):
        node = vis["regions"][f"r{k}"]
        if r["type"] == "sphere":
            node.set_object(mg.Sphere(r["radius"]), mat)
            node.set_transform(mtf.translation_matrix(r["center"]))
        elif r["type"] == "box":
            node.set_object(mg.Box((r["high"] - r["low"]).tolist()), mat)
            node.set_transform(mtf.translation_matrix(0.5 * (r["low"] + r["high"])))
        else:  # a 60 mm square, 4 mm thick, on the forbidden side of the plane
            n = r["normal"] / np.linalg.norm(r["normal"])
            centre = r["point"].copy()
            if len(pos):  # the plane's point nearest the targets
                c = pos.mean(axis=0)
                centre = c - ((c - r["point"]) @ n) * n
            node.set_object(mg.Box([0.06, 0.06, 0.004]), mat)
            node.set_transform(mtf.translation_matrix(centre - 0.002 * n) @ _align_z(n))
    if regions:
        drawn["regions"] = len(regions)
    perf, when = scene_perforations(meta)
    for k, p in enumerate(perf):
        node = vis["perforations"][f"p{k}"]
        node["ball"].set_object(mg.Sphere(0.0009), _on_top(PERFORATION_COLOR))
        node.set_transform(mtf.translation_matrix(p))
        # hidden (scale ~0) until its time, then shown
        f_on = int(np.searchsorted(times, t0 + when[k]))
        for f, s in ((0, 1e-3), (max(f_on - 1, 0), 1e-3), (f_on, 1.0)):
            if f < len(times):
                with anim.at_frame(vis, f) as frame:
                    frame["perforations"][f"p{k}"]["ball"].set_property(
                        "scale", "vector3", [s, s, s])
    if len(perf):
        drawn["perforations"] = len(perf)
    return drawn


def _run_label(log: RunLog) -> str:
    m = log.meta
    bits = [m.get("backend"), m.get("experiment")]
    if m.get("mode") and m.get("mode") != m.get("experiment"):
        bits.append(f"{m['mode']} mode")
    return " \u00b7 ".join(str(b) for b in bits if b)


def _run_name(log: RunLog) -> str:
    name = log.path.name
    for suffix in (".gz", ".csv"):
        name = name.removesuffix(suffix)
    return name


def draw(vis: meshcat.Visualizer, logs: list[RunLog], *, fps: float = 30.0,
         probe: bool | None = None, ghost_opacity: float = GHOST_OPACITY,
         play: bool = True) -> dict:
    """Draws the replay scene of ``logs`` into ``vis`` (see the module docstring) and returns
    the page's configuration (:func:`page_overlay`)."""
    if not 1 <= len(logs) <= 2:
        raise ValueError(f"replay takes one or two logs, got {len(logs)}")
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [1.0, 1.0, 1.0])
    vis["/Background"].set_property("bottom_color", [0.85, 0.87, 0.9])

    times = frame_times(logs[0], fps)
    anim = meshcat.animation.Animation(default_framerate=fps)
    runs = []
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
        runs.append({"name": _run_name(log), "role": root, "detail": _run_label(log),
                     "probe": with_probe})
        if k == 0:
            home = frame_home(model, log, times)
            _, target_pos, _ = scene_targets(log.meta)
            extra = np.concatenate([_platform(log), log.reference, target_pos])
            points = _workspace_points(model, home, extra)  # with the probe where drawn
            fraction = ROBOT_FRACTION
            if with_probe:  # the whole probe in the frame, the robot as large as that allows
                bare = compile_model(log.params, probe=False)
                robot = _workspace_points(bare, frame_home(bare, log, times), extra)
                fraction = min(0.85, ROBOT_FRACTION * np.ptp(points[:, 2]) /
                               max(np.ptp(robot[:, 2]), 1e-9))
            # a close-up of the targets and the platform's path
            pts = np.concatenate([target_pos, _platform(log), log.reference])
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            close = None
            if len(pts) >= 2 and np.ptp(pts, axis=0).max() > 1e-4:  # at least the platform's
                mid = 0.5 * (pts.min(axis=0) + pts.max(axis=0))  # size, the camera outside it
                close = np.concatenate([pts, mid + CLOSE_MIN_HALF * np.vstack([np.eye(3),
                                                                               -np.eye(3)])])

    log = logs[0]
    legend = []
    ref = log.reference
    has_ref = bool(np.isfinite(ref).all(axis=1).any())
    idx = _decimate(len(log))
    colorbar = None
    if has_ref:
        err = tracking_error(log)
        vmax = _nice_max(float(np.nanmax(err)) * 1e3 if np.isfinite(err).any() else 1.0)
        _set_tube(vis["reference"], ref[idx], REFERENCE_RADIUS, REFERENCE_COLOR)
        _set_tube(vis["path"], _platform(log)[idx], PATH_RADIUS, PATH_COLOR,
                  error_colors(err[idx] * 1e3, vmax))
        legend.append({"kind": "line", "color": REFERENCE_COLOR, "label": "reference"})
        legend.append({"kind": "gradient", "color": ERROR_COLORS[0],
                       "label": "platform path, coloured by tracking error"})
        colorbar = {"label": "tracking error", "unit": "mm", "min": 0.0, "max": vmax,
                    "colors": list(ERROR_COLORS),
                    "max_error": float(np.nanmax(err) * 1e3) if np.isfinite(err).any()
                    else None}
    else:
        if _set_tube(vis["path"], _platform(log)[idx], PATH_RADIUS, PATH_COLOR):
            legend.append({"kind": "line", "color": PATH_COLOR, "label": "platform path"})
    drawn = _add_guidance(vis, log.meta, times, float(times[0]), anim)
    if drawn.get("targets"):
        label = f"targets ({drawn['targets']})" + (", probe axes" if drawn["axes"] else "")
        legend.append({"kind": "dot", "color": TARGET_COLOR, "label": label})
    if drawn.get("perforations"):
        legend.append({"kind": "dot", "color": PERFORATION_COLOR,
                       "label": f"perforations ({drawn['perforations']})"})
    if drawn.get("regions"):
        legend.append({"kind": "region", "color": REGION_COLOR,
                       "label": f"forbidden regions ({drawn['regions']})"})
    if any(r["probe"] for r in runs):
        legend.append({"kind": "line", "color": "#9a9a9a", "label": "TRUS probe"})

    views = _camera_views(points, close, fraction)
    # the page's script sets the view (the orbit target too); meshcat's camera lives in
    # three.js's y-up world, (x, y, z)_camera = (x, z, -y)_world
    w = views["default"]["position"]
    cam = vis["/Cameras/default/rotated/<object>"]
    cam.set_property("position", [w[0], w[2], -w[1]])
    cam.set_property("fov", FOV)
    vis.set_animation(anim, play=play, repetitions=1)
    return {"runs": runs, "t0": float(times[0]), "t_end": float(log.time[-1]),
            "fps": fps, "frames": len(times), "views": views, "legend": legend,
            "colorbar": colorbar, "drawn": drawn}


def build(logs: list[RunLog], *, fps: float = 30.0, probe: bool | None = None,
          ghost_opacity: float = GHOST_OPACITY, play: bool = True,
          host: str = server.DEFAULT_HOST, port: int | None = None) -> meshcat.Visualizer:
    """The replay scene of one log, or two (the second as a ghost), on a new server whose web
    server listens on ``host`` (:mod:`falcon_twin.replay.server`); see the module docstring.
    The page with the controls is :func:`page_url`; stop with :func:`shutdown`.

    ``probe`` draws the TRUS probe (default: the log's ``probe`` metadata, else no probe).
    """
    if not 1 <= len(logs) <= 2:
        raise ValueError(f"replay takes one or two logs, got {len(logs)}")
    proc, zmq_url, _ = server.start(host, port)
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL
            vis = meshcat.Visualizer(zmq_url=zmq_url)
        vis.window.server_proc = proc
        config = draw(vis, logs, fps=fps, probe=probe, ghost_opacity=ghost_opacity, play=play)
        vis.window.replay_config = config
        server.set_page(vis, _served_page(config))
    except BaseException:
        server.stop(proc)
        raise
    return vis


def page_url(vis: meshcat.Visualizer) -> str:
    """The address of the replay page with its controls on the server of :func:`build`."""
    return vis.url().rstrip("/") + "/" + server.PAGE_PATH.rsplit("/", 1)[-1]


def shutdown(vis: meshcat.Visualizer) -> None:
    """Stops the meshcat server process (its whole process group) a :func:`build` started."""
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None:
        server.stop(proc)
    vis.window.zmq_socket.close(linger=0)


# -- the page -------------------------------------------------------------------------------
_OVERLAY_CSS = """
#falcon-hud, #falcon-colorbar, #fr-legend { position: fixed; z-index: 10; font: 13px/1.35 system-ui,
  -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: #1d2430;
  background: rgba(255, 255, 255, 0.88); border: 1px solid #c9ced6; border-radius: 6px;
  box-shadow: 0 1px 4px rgba(0, 0, 0, 0.12); }
#falcon-hud { top: 10px; left: 10px; padding: 7px 9px; max-width: 270px; }
#fr-legend { bottom: 12px; left: 12px; padding: 6px 10px; max-width: 270px; }
#falcon-hud .fr-row { display: flex; align-items: center; gap: 5px; margin: 1px 0 5px 0;
  flex-wrap: wrap; }
#falcon-hud button, #falcon-hud select { font: inherit; padding: 1px 6px; border-radius: 4px;
  border: 1px solid #9aa3ae; background: #f4f6f8; color: #1d2430; cursor: pointer; }
#falcon-hud button:hover { background: #e4e9ef; }
#falcon-hud button.fr-on { background: #1d4f91; border-color: #1d4f91; color: #fff; }
#fr-time { font-variant-numeric: tabular-nums; font-weight: 600; }
#fr-runs { margin: 0 0 6px 0; }
#fr-runs div { white-space: nowrap; overflow: hidden; text-overflow: ellipsis; }
.fr-detail { color: #5a6472; font-size: 12px; }

#fr-legend div { display: flex; align-items: center; gap: 6px; }
.fr-sw { display: inline-block; width: 18px; height: 10px; flex: none; }
.fr-sw.line { height: 3px; }
.fr-sw.dot { width: 10px; height: 10px; border-radius: 50%; margin: 0 4px; }
.fr-sw.region { opacity: 0.45; border-radius: 2px; }
.fr-sw.solid { background: #c97d2a; }
.fr-sw.ghost { background: #c97d2a; opacity: 0.35; }
#falcon-colorbar { bottom: 12px; right: 12px; padding: 8px 12px 6px 12px; width: 230px; }
#fr-cb-title { font-weight: 600; margin-bottom: 4px; }
#fr-cb-bar { height: 12px; border: 1px solid #8a929c; border-radius: 2px; }
#fr-cb-ticks { position: relative; height: 16px; font-size: 12px;
  font-variant-numeric: tabular-nums; }
#fr-cb-ticks span { position: absolute; top: 1px; transform: translateX(-50%); }
#fr-cb-ticks span:first-child { transform: none; }
#fr-cb-ticks span:last-child { transform: translateX(-100%); }
"""

_OVERLAY_JS = r"""
(function () {
  var C = window.FALCON_REPLAY;
  function el(id) { return document.getElementById(id); }
  function fmt(t) { return t.toFixed(3) + " s"; }
  function ready() { return typeof viewer !== "undefined" && viewer.animator &&
                            viewer.animator.actions.length > 0; }
  function animTime() {
    var a = viewer.animator, t = 0;
    for (var i = 0; i < a.actions.length; i++) t = Math.max(t, a.actions[i].time);
    return t;
  }
  window.falconReplay = {
    time: function () { return C.t0 + animTime(); },
    setView: function (name) {
      var v = C.views[name];
      if (!v || typeof viewer === "undefined") return false;
      // three.js's world is y up: meshcat's scene root turns its z-up world onto it and the
      // camera's node turns back, so the camera and its orbit target are in (x, z, -y)
      var p = v.position, c = v.centre;
      viewer.camera.position.set(p[0], p[2], -p[1]);
      viewer.controls.target.set(c[0], c[2], -c[1]);
      viewer.controls.update();
      viewer.set_dirty();
      var bs = document.querySelectorAll("#falcon-hud button[data-view]");
      for (var i = 0; i < bs.length; i++)
        bs[i].classList.toggle("fr-on", bs[i].getAttribute("data-view") === name);
      return true;
    },
    pause: function () {
      if (!ready()) return;
      if (viewer.animator.playing) viewer.animator.pause();
      history.replaceState(null, "", "#t=" + falconReplay.time().toFixed(3));
      refresh();
    },
    play: function () {
      if (!ready()) return;
      if (!viewer.animator.playing) viewer.animator.play();
      refresh();
    },
    togglePlay: function () {
      if (ready() && viewer.animator.playing) falconReplay.pause(); else falconReplay.play();
    },
    setSpeed: function (s) { viewer.animator.mixer.timeScale = s; }
  };
  el("fr-play").addEventListener("click", falconReplay.togglePlay);
  el("fr-speed").addEventListener("change", function (e) {
    falconReplay.setSpeed(parseFloat(e.target.value)); });
  var bs = document.querySelectorAll("#falcon-hud button[data-view]");
  for (var i = 0; i < bs.length; i++) bs[i].addEventListener("click", function (e) {
    falconReplay.setView(e.currentTarget.getAttribute("data-view")); });
  var viewSet = false;
  function refresh() {
    if (typeof viewer === "undefined") return;
    if (!viewSet && viewer.camera && viewer.controls) {
      viewSet = falconReplay.setView("default");
      if (viewer.gui && viewer.gui.close) viewer.gui.close();
    }
    if (!ready()) { el("fr-time").textContent = "loading..."; return; }
    el("fr-time").textContent = "t = " + fmt(falconReplay.time());
    el("fr-play").textContent = viewer.animator.playing ? "Pause" : "Play";
  }
  falconReplay.refresh = refresh;
  setInterval(refresh, 50);
})();
"""

# ``page.html#t=1.5`` opens the replay paused at 1.5 s of log time (after the scene loaded).
_SEEK_SCRIPT = """<script>
(function () {
  var m = /[#&]t=([0-9.eE+-]+)/.exec(window.location.hash);
  if (!m) return;
  var t = parseFloat(m[1]);
  var t0 = (window.FALCON_REPLAY || {t0: 0}).t0;
  var tries = 0;
  var timer = setInterval(function () {
    var a = viewer.animator;
    if ((a.actions.length > 0) || ++tries > 200) {
      clearInterval(timer);
      a.pause(); a.seek(t - t0); a.display_progress(t - t0);
      if (window.falconReplay) falconReplay.refresh();
      document.title = "replay ready t=" + t;
    }
  }, 25);
})();
</script>
"""


def page_overlay(config: dict) -> str:
    """The page's controls, legend and colour bar (HTML, CSS and script; needs meshcat's
    ``viewer`` on the page) for the ``config`` of :func:`draw`."""
    e = _html.escape
    runs = []
    for r in config["runs"]:
        kind = "solid" if r["role"] == "robot" else "ghost"
        what = "robot" if r["role"] == "robot" else "ghost (translucent)"
        detail = f'<div class="fr-detail">{e(r["detail"])}</div>' if r["detail"] else ""
        runs.append(f'<div title="{e(r["name"])}"><span class="fr-sw {kind}"></span> '
                    f'<b>{what}</b>: {e(r["name"])}</div>{detail}')
    legend = []
    for item in config["legend"]:
        style = f"background:{item['color']}"
        if item["kind"] == "gradient":
            style = "background:linear-gradient(90deg," + ",".join(
                config["colorbar"]["colors"]) + ")"
        legend.append(f'<div><span class="fr-sw {item["kind"]}" style="{style}"></span>'
                      f'{e(item["label"])}</div>')
    speeds = "".join(f'<option value="{s}"{" selected" if s == 1 else ""}>{s:g}x</option>'
                     for s in (0.1, 0.25, 0.5, 1, 2, 4))
    views = "".join(f'<button data-view="{k}" title="{e(_VIEW_LABELS[k][1])}">'
                    f'{e(_VIEW_LABELS[k][0])}</button>' for k in config["views"])
    span = f"log {config['t0']:.3f} to {config['t_end']:.3f} s"
    hud = (f'<div id="falcon-hud"><div class="fr-row"><button id="fr-play">Pause</button>'
           f'<label>speed <select id="fr-speed">{speeds}</select></label>'
           f'<span id="fr-time">loading...</span></div>'
           f'<div class="fr-row"><span class="fr-detail">{span}</span></div>'
           f'<div id="fr-runs">{"".join(runs)}</div>'
           f'<div class="fr-row">{views}</div></div>'
           f'<div id="fr-legend">{"".join(legend)}</div>')
    cb = config.get("colorbar")
    if cb:
        n = 5
        ticks = "".join(
            f'<span style="left:{100 * k / (n - 1):.1f}%">{cb["max"] * k / (n - 1):g}</span>'
            for k in range(n))
        worst = (f' <span class="fr-detail">(max {cb["max_error"]:.1f})</span>'
                 if cb.get("max_error") is not None else "")
        hud += (f'<div id="falcon-colorbar"><div id="fr-cb-title">{e(cb["label"])} '
                f'({e(cb["unit"])}){worst}</div>'
                f'<div id="fr-cb-bar" style="background:linear-gradient(90deg,'
                f'{",".join(cb["colors"])})"></div><div id="fr-cb-ticks">{ticks}</div></div>')
    public = {k: config[k] for k in ("runs", "t0", "t_end", "views", "colorbar", "drawn")}
    return (f"<style>{_OVERLAY_CSS}</style>{hud}"
            f"<script>window.FALCON_REPLAY = {json.dumps(public)};</script>"
            f"<script>{_OVERLAY_JS}</script>" + _SEEK_SCRIPT)


def _title(config: dict) -> str:
    names = [r["name"] for r in config["runs"]]
    return "replay: " + (f"{names[0]} (ghost {names[1]})" if len(names) > 1 else names[0])


def _served_page(config: dict) -> str:
    """meshcat's viewer page (scripts from the server's /static/) with the overlay."""
    return (f'<!DOCTYPE html><html><head><meta charset="utf-8"><link rel="icon" href="data:,">'
            f'<title>'
            f'{_html.escape(_title(config))}</title></head><body>'
            f'<div id="meshcat-pane"></div><script src="main.min.js"></script>'
            f'<script>var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));'
            f'viewer.connect();</script>'
            f'<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; '
            f'overflow: hidden;}}</style>{page_overlay(config)}</body></html>')


def write_html(logs: list[RunLog], path, **kwargs) -> Path:
    """Writes the self-contained replay page of ``logs`` to ``path``; returns the path."""
    path = Path(path)
    vis = build(logs, **kwargs)
    try:
        page = vis.static_html()
        config = vis.window.replay_config
    finally:
        shutdown(vis)
    page = page.replace("<title>MeshCat</title>",
                        f"<title>{_html.escape(_title(config))}</title>", 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page.replace("</body>", page_overlay(config) + "</body>", 1),
                    encoding="utf-8")
    return path

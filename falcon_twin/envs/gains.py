"""The tunable gains of the Cartesian PID force controller (thesis 6.1-6.2, Fig 18) and the
small TOML file that holds a tuned set.

The controller is :class:`~falcon_twin.control.haptic.HapticController`,
``F = K_p (x* - x) + K_i int (x* - x) dt + K_d (x*_dot - x_dot)`` (Fig 18 with the D and I terms
proposed in 6.2), the controller of the ellipse experiment
(:mod:`falcon_twin.experiments.ellipse`). Its hand-tuned gains, where tuning starts, are
:data:`falcon_twin.control.gains.HAND_TUNED`.

The gains live in a log-scaled box (:data:`BOUNDS`): a normalised action ``a`` in [-1, 1]
maps to ``g = exp(log lo + (a + 1) / 2 (log hi - log lo))`` (:func:`from_action`), so equal
steps of ``a`` are equal ratios of the gain, which is how gains are tuned by hand.

File format (TOML; SI units, written in the comments)::

    # falcon-twin gains of the Cartesian PID force controller (Fig 18)
    controller = "haptic"
    robot = "original"
    [gains]
    kp = 812.5   # N/m
    ki = 2400.0  # N/(m s)
    kd = 9.1     # N s/m
    [tuning]      # optional: how the gains were found (free-form numbers and strings)

:func:`load_gains` returns ``{"kp": ..., "ki": ..., "kd": ...}``, the form
:func:`falcon_twin.experiments.ellipse.default_cases` takes as ``gains``.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from falcon_twin.control.gains import HAND_TUNED

__all__ = [
    "GAIN_NAMES",
    "UNITS",
    "BOUNDS",
    "CONTROLLER",
    "hand_tuned",
    "to_action",
    "from_action",
    "save_gains",
    "load_gains",
]

CONTROLLER = "haptic"
GAIN_NAMES = ("kp", "ki", "kd")
UNITS = {"kp": "N/m", "ki": "N/(m s)", "kd": "N s/m"}
#: log-scaled box of each gain (low, high), SI
BOUNDS = {"kp": (20.0, 20000.0), "ki": (10.0, 100000.0), "kd": (0.2, 200.0)}


def hand_tuned() -> dict[str, float]:
    """The hand-tuned gains :data:`falcon_twin.control.gains.HAND_TUNED` in the order of
    :data:`GAIN_NAMES` (kp, ki, kd), SI."""
    return {k: float(HAND_TUNED[k]) for k in GAIN_NAMES}


def _log_bounds() -> tuple[np.ndarray, np.ndarray]:
    lo = np.log([BOUNDS[k][0] for k in GAIN_NAMES])
    hi = np.log([BOUNDS[k][1] for k in GAIN_NAMES])
    return lo, hi


def from_action(action) -> dict[str, float]:
    """Gains of a normalised action ``(3,)`` in [-1, 1] (clipped): log-linear in the box."""
    a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
    if a.shape != (len(GAIN_NAMES),):
        raise ValueError(f"action must have shape ({len(GAIN_NAMES)},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    lo, hi = _log_bounds()
    g = np.exp(lo + 0.5 * (a + 1.0) * (hi - lo))  # log-scaled box
    # exp(log(hi)) can exceed hi by an ulp: keep the edges inside the box save_gains accepts
    g = np.clip(g, [BOUNDS[k][0] for k in GAIN_NAMES], [BOUNDS[k][1] for k in GAIN_NAMES])
    return dict(zip(GAIN_NAMES, (float(v) for v in g), strict=True))


def to_action(gains: dict) -> np.ndarray:
    """Inverse of :func:`from_action`; raises ``ValueError`` for a gain outside its box."""
    _check(gains)
    lo, hi = _log_bounds()
    g = np.log([float(gains[k]) for k in GAIN_NAMES])
    return 2.0 * (g - lo) / (hi - lo) - 1.0


def _check(gains: dict) -> None:
    missing = [k for k in GAIN_NAMES if k not in gains]
    if missing:
        raise ValueError(f"gains lack {', '.join(missing)}; expected {', '.join(GAIN_NAMES)}")
    unknown = [k for k in gains if k not in GAIN_NAMES]
    if unknown:
        raise ValueError(f"unknown gains {', '.join(unknown)}; expected {', '.join(GAIN_NAMES)}")
    for k in GAIN_NAMES:
        v = gains[k]
        lo, hi = BOUNDS[k]
        if not (isinstance(v, int | float) and math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"gain {k} = {v!r} {UNITS[k]} lies outside [{lo}, {hi}]")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ValueError(f"cannot write {v!r} ({type(v).__name__}) to a gains file")


def save_gains(path: str | Path, gains: dict, *, robot: str, tuning: dict | None = None) -> Path:
    """Write ``gains`` (kp, ki, kd, SI) for ``robot`` to a TOML file; ``tuning`` is an optional
    flat table of how they were found. Returns the path."""
    _check(gains)
    lines = [
        "# falcon-twin gains of the Cartesian PID force controller (thesis Fig 18), SI units",
        f"controller = {_toml_value(CONTROLLER)}",
        f"robot = {_toml_value(robot)}",
        "",
        "[gains]",
    ]
    lines += [f"{k} = {float(gains[k])!r}  # {UNITS[k]}" for k in GAIN_NAMES]
    if tuning:
        lines += ["", "[tuning]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in tuning.items()]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path


def load_gains(path: str | Path, *, robot: str | None = None) -> dict[str, float]:
    """``{"kp", "ki", "kd"}`` (SI) from a file written by :func:`save_gains`. With ``robot``,
    a file tuned for another robot raises ``ValueError``."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML: {exc}") from None
    if data.get("controller") != CONTROLLER:
        raise ValueError(f"{path}: controller must be {CONTROLLER!r}, got "
                         f"{data.get('controller')!r}")
    if robot is not None and data.get("robot") != robot:
        raise ValueError(f"{path}: gains were tuned for robot {data.get('robot')!r}, "
                         f"not {robot!r}")
    gains = data.get("gains")
    if not isinstance(gains, dict):
        raise ValueError(f"{path}: missing the [gains] table")
    try:
        _check(gains)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return {k: float(gains[k]) for k in GAIN_NAMES}

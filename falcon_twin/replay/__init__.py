"""Replays of run logs in meshcat (browser), from the compiled MuJoCo model."""

from falcon_twin.replay.replay import (
    GHOST_OPACITY,
    build,
    frame_times,
    log_angles,
    page_url,
    shutdown,
    tracking_error,
    write_html,
)
from falcon_twin.replay.scene import add_model, body_transforms

__all__ = [
    "build", "write_html",
    "frame_times", "log_angles", "GHOST_OPACITY", "add_model", "body_transforms", "page_url",
    "shutdown", "tracking_error",
]

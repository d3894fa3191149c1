"""What the Falcon environments share: the robot from a preset or a parameter file, the
simulator backend and offscreen rendering.

The environments drive the robot only through the plant core: :class:`falcon_twin.backends.sim.
SimBackend` (the generated MJCF of :mod:`falcon_twin.model`, the DC motor law of
:mod:`falcon_twin.motor` and the encoder quantisation), exactly as a controller does, or, on
Track-v0's compiled path, :class:`falcon_twin.plant.batch.BatchPlant` (the same plant for N
robots); they add no physics of their own.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from falcon_twin.backends.sim import SimBackend
from falcon_twin.params import PRESETS, FalconParams

__all__ = ["resolve_robot", "make_sim", "OffscreenRenderer"]


def resolve_robot(preset: str | None = "original", params_file: str | Path | None = None,
                  params: FalconParams | None = None) -> FalconParams:
    """The robot of an env: ``params`` if given, else the file ``params_file`` (TOML or JSON,
    mm and degrees), else the preset ``preset``, through :meth:`FalconParams.resolve`. Bad
    names and files raise ``ValueError``."""
    if params is not None:
        if not isinstance(params, FalconParams):
            raise ValueError(f"params must be a FalconParams, got {type(params).__name__}")
        return params
    if params_file is not None:
        if not Path(params_file).is_file():
            raise ValueError(f"params_file {str(params_file)!r} does not exist")
        return FalconParams.resolve(Path(params_file))
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid presets: {', '.join(sorted(PRESETS))}")
    return FalconParams.resolve(preset)


def make_sim(params: FalconParams, control_period: float, **kwargs):
    """An open :class:`~falcon_twin.backends.sim.SimBackend` of ``params``."""
    return SimBackend(params, control_period=control_period, **kwargs).open()


class OffscreenRenderer:
    """RGB frames ``(height, width, 3)`` uint8 of a MuJoCo model through MuJoCo's offscreen
    renderer, from a free camera aimed at ``lookat`` (m). MuJoCo takes its GL backend from
    ``MUJOCO_GL`` when it is first imported (``egl`` or ``osmesa`` headless; see
    :mod:`falcon_twin.envs`)."""

    def __init__(self, model, width: int, height: int, lookat, distance: float) -> None:
        self._mujoco = mujoco
        self.renderer = mujoco.Renderer(model, height=int(height), width=int(width))
        cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, cam)
        cam.lookat[:] = np.asarray(lookat, dtype=float)
        cam.distance = float(distance)
        cam.azimuth = 135.0
        cam.elevation = -20.0
        self.camera = cam

    def render(self, data) -> np.ndarray:
        self.renderer.update_scene(data, camera=self.camera)
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()

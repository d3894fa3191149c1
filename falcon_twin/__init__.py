"""falcon-twin: MuJoCo simulation and digital twin of a re-optimized Novint Falcon.

The public API index. Layers, lowest first: ``params`` -> ``kinematics``, ``dynamics`` ->
``model`` -> ``backends`` -> ``control`` -> ``envs``, ``experiments``.
"""

from falcon_twin.kinematics import NotConvergedError, UnreachableError
from falcon_twin.params import PRESETS, FalconParams

__all__ = ["FalconParams", "PRESETS", "UnreachableError", "NotConvergedError"]
__version__ = "0.1.0"

import numpy as np
import pytest

from falcon_twin import FalconParams, workspace

PRESET_NAMES = ("original", "novint", "optimized")


@pytest.fixture(params=PRESET_NAMES)
def preset(request) -> FalconParams:
    return FalconParams.preset(request.param)


def random_usable_points(params: FalconParams, n: int, seed: int = 0) -> np.ndarray:
    """``n`` random points of the usable workspace (rejection sampling in its bounding box)."""
    rng = np.random.default_rng(seed)
    reach = params.a + params.b + 2 * params.d + abs(params.r - params.c)
    out = []
    count = 0
    while count < n:
        pts = rng.uniform([-reach, -reach, 0.0], [reach, reach, 2 * reach], size=(20 * n, 3))
        pts = pts[workspace.usable(params, pts)]
        out.append(pts)
        count += len(pts)
    return np.concatenate(out)[:n]

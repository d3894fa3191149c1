import numpy as np
import pytest

from falcon_twin import FalconParams, workspace

PRESET_NAMES = ("original", "novint", "optimized")


def pytest_collection_modifyitems(items):
    """The tests marked slow run first (in their collected order, the others after them): on
    several workers (``make test``: pytest-xdist) a long test that started last would keep the
    run waiting on it alone."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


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

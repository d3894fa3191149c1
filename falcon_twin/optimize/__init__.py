"""Data-based kinematic optimisation of the Falcon (thesis section 4, ERRATA E9-E12).

* :func:`cost`: Algorithm 1's cost of one parameter set, ``(mean eq 44, points reached)``;
  faithful: a point counts where the inverse model exists for every leg (the thesis states no
  joint ranges), ``joint_limits=True`` adds the joint ranges (the well-posed mode's default).
* :mod:`~falcon_twin.optimize.grid`: grids over ``[a, b, d, r, pv0, z]`` (Tables 2 and 3).
* :func:`grid_search`, :func:`algorithm1`: the discrete search with its refinement, on the fast
  kernel (:mod:`~falcon_twin.optimize.kernel`, checked against
  :mod:`~falcon_twin.optimize.reference`), locally or on a Dask cluster.
* :mod:`~falcon_twin.optimize.wellposed`: the well-posed objective and its continuous polish.
"""

from falcon_twin.optimize.cost import CostDetails, cost, cost_details
from falcon_twin.optimize.grid import (
    GRID_PRESETS,
    PARAM_NAMES,
    TABLE2,
    TABLE3,
    Grid,
    GridFormatError,
    load_grid,
    resolve_grid,
)
from falcon_twin.optimize.report import design_row, thesis_optimum
from falcon_twin.optimize.search import (
    DEFAULT_COVERAGE,
    DEFAULT_DET_MARGIN,
    MODES,
    SearchResult,
    algorithm1,
    grid_search,
    refine_grid,
)
from falcon_twin.optimize.wellposed import (
    PolishResult,
    WellPosedResult,
    polish,
    wellposed_optimize,
)

__all__ = [
    "cost", "cost_details", "CostDetails",
    "Grid", "GridFormatError", "GRID_PRESETS", "PARAM_NAMES", "TABLE2", "TABLE3", "load_grid",
    "resolve_grid",
    "SearchResult", "grid_search", "refine_grid", "algorithm1", "MODES", "DEFAULT_COVERAGE",
    "DEFAULT_DET_MARGIN",
    "wellposed_optimize", "polish", "PolishResult", "WellPosedResult",
    "design_row", "thesis_optimum",
]

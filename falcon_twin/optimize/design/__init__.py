"""The designer's optimisation (``falcon-twin design``): a Pareto front of coverage, force in
every direction and size on a pose cloud, with pymoo's NSGA-II over numba kernels.

* :mod:`~falcon_twin.optimize.design.space`: decision variables, bounds files, joint ranges
  and masses that scale with the design;
* :mod:`~falcon_twin.optimize.design.evaluate`: the batched kernels of the objectives;
* :mod:`~falcon_twin.optimize.design.problem`: the evaluator (local or Dask), NSGA-II, the
  front, the knee pick and the goal's verdict;
* :mod:`~falcon_twin.optimize.design.robustness`: other seeds (a tracked cloud: a bootstrap of
  its patients), leave-one-patient-out, misplacement;
* :mod:`~falcon_twin.optimize.design.report`: the front's rows and files, the numpy
  cross-check and the pick's dense hazard re-check (the whole run is
  :func:`falcon_twin.experiments.design.run_designer`).
"""

from falcon_twin.optimize.design.evaluate import METRICS, PointMaps, evaluate_packed, point_maps
from falcon_twin.optimize.design.problem import (
    GOAL,
    Designer,
    DesignTable,
    FrontResult,
    Settings,
    pack_params,
    pick_knee,
    run_nsga2,
    torque_verdict,
)
from falcon_twin.optimize.design.robustness import robustness
from falcon_twin.optimize.design.space import (
    DEFAULT_BOUNDS_MM,
    DesignSpace,
    DesignSpaceError,
    Rules,
    load_space,
)

__all__ = [
    "METRICS", "PointMaps", "evaluate_packed", "point_maps",
    "GOAL", "Designer", "DesignTable", "FrontResult", "Settings", "pack_params", "pick_knee",
    "run_nsga2", "torque_verdict", "robustness",
    "DEFAULT_BOUNDS_MM", "DesignSpace", "DesignSpaceError", "Rules", "load_space",
]

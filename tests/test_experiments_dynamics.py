"""validate_dynamics: eq 39 against the lumped MJCF (bound 1 %), and the realistic difference."""

import json

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.experiments import validate_dynamics as vd


@pytest.fixture(scope="module")
def params():
    return FalconParams.preset("original")


def test_lumped_model_within_bound_and_realistic_differs(params):
    ex = vd.excite(params, "lumped", duration=1.5, seed=3)
    res = vd.compare(params, ex)
    assert ex.limit_rows == 0  # the excitation never touched a joint stop
    assert np.min(res["excursion_deg"]) > 1.0  # and really moved the robot
    # docs/control.md publishes 0.70 % (the 3 s default run; bound 1 %) and 15 % for the
    # realistic model; this 1.5 s run measures 0.59 % and 15.1 %
    assert res["rel_rms_error"] < min(vd.BOUND, 0.008)
    real = vd.compare(params, vd.excite(params, "realistic", duration=1.5, seed=3))
    assert real["rel_rms_error"] == pytest.approx(0.15, abs=0.02)


def test_optimized_lumped_model_near_its_published_error():
    """docs/control.md: 0.08 % for the optimized robot (3 s default run); this 1.5 s run
    measures 0.069 %."""
    p = FalconParams.preset("optimized")
    ex = vd.excite(p, "lumped", duration=1.5, seed=3)
    assert ex.limit_rows == 0
    assert vd.compare(p, ex)["rel_rms_error"] < 0.0015


def test_a_wrong_model_fails_the_bound(params):
    """The comparison is sensitive: eq 39 with a 10 % heavier platform misses the bound."""
    ex = vd.excite(params, "lumped", duration=1.5, seed=3)
    wrong = params.replace(m_c=params.m_c * 1.1)
    assert vd.compare(wrong, ex)["rel_rms_error"] > vd.BOUND


@pytest.mark.slow
def test_run_writes_results_folder(params, tmp_path):
    m = vd.run(params, tmp_path, duration=1.0, convergence=False, variants=False)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["lumped"]["passed"] is True
    assert saved["lumped"]["rel_rms_error"] == pytest.approx(m["lumped"]["rel_rms_error"])
    assert (tmp_path / "torques.png").stat().st_size > 10_000
    data = np.load(tmp_path / "lumped.npz")
    assert data["tau_applied"].shape == data["tau_model"].shape == (1000, 3)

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
    # docs/control.md publishes 0.69 % (the 3 s default run; bound 1 %) and 15 % for the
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


@pytest.mark.parametrize("name,lumped,realistic,no_friction,no_knee", [
    ("original", 0.69, 15, 6.3, 2.7), ("optimized", 0.08, 11, 10.4, 5.1)])
def test_published_figures_of_the_default_run(tmp_path, name, lumped, realistic, no_friction,
                                              no_knee):
    """docs/control.md's validate-dynamics figures (``falcon-twin validate-dynamics`` at its
    defaults: 3 s, seed 0), percent, to the printed digits: the lumped error (original 0.34 %
    at a 0.5 ms timestep), the realistic one and its decomposition (without dry friction, then
    without the knee masses too). About 6 s of CPU per robot."""
    m = vd.run(FalconParams.preset(name), tmp_path, plot=False,
               convergence=name == "original")
    assert m["lumped"]["rel_rms_error"] * 100 == pytest.approx(lumped, abs=0.005)
    if name == "original":
        conv = m["lumped"]["timestep_convergence"]
        assert conv["0.5 ms"] * 100 == pytest.approx(0.34, abs=0.005)
    assert m["realistic"]["rel_rms_error"] * 100 == pytest.approx(realistic, abs=0.5)
    steps = list(m["realistic"]["decomposition_rel_rms_error"].values())
    assert steps[1] * 100 == pytest.approx(no_friction, abs=0.05)
    assert steps[2] * 100 == pytest.approx(no_knee, abs=0.05)

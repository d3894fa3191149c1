"""design_pid on the simulator: the designed velocity loop's step against its prediction."""

import json

import pytest

from falcon_twin import FalconParams
from falcon_twin.experiments import design_pid


@pytest.mark.slow
def test_design_pid_simulated_step_close_to_prediction(tmp_path):
    m = design_pid.run_experiment(FalconParams.preset("original"), tmp_path, joints=(0,))
    row = m["joints"][0]
    assert row["margins"]["phase_margin_deg"] == pytest.approx(60.0, abs=1.0)
    assert row["margins"]["gain_margin_db"] >= 10.0
    pred, sim = row["predicted"], row["simulated"]
    # the simulated rise time is within a factor 2 of the prediction, and the loop settles
    assert 0.5 * pred["rise_time_s"] < sim["rise_time_s"] < 2.0 * pred["rise_time_s"]
    assert sim["settling_time_s"] < 0.3
    assert row["rms_difference_rad_s"] < 0.15
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["joints"][0]["gains"]["kp"] == pytest.approx(row["gains"]["kp"])
    assert (tmp_path / "step_responses.png").stat().st_size > 10_000

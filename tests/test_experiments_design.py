"""design_pid on the simulator: the designed velocity loop's step against its prediction."""

import json

import pytest

from falcon_twin import FalconParams
from falcon_twin.experiments import design_pid


@pytest.mark.slow
def test_design_pid_simulated_step_close_to_prediction(tmp_path):
    m = design_pid.run_experiment(FalconParams.preset("original"), tmp_path, joints=(0,))
    row = m["joints"][0]
    # docs/control.md publishes the original robot's design: kp 0.058, ki 0.83, gain margin
    # 19 dB (>= 10 asked), crossover 56 rad/s; predicted rise 15 ms, settling 122 ms,
    # overshoot 22 %; simulated (realistic model) 20 ms, 62 ms, 7 % (measured 0.0584, 0.834,
    # 19.4 dB, 55.7 rad/s; 15, 122 ms, 21.9 %; 20, 62 ms, 7.2 %)
    assert row["margins"]["phase_margin_deg"] == pytest.approx(60.0, abs=1.0)
    assert row["margins"]["gain_margin_db"] == pytest.approx(19.4, abs=0.5)
    assert row["margins"]["crossover_rad_s"] == pytest.approx(56.0, rel=0.03)
    assert row["gains"]["kp"] == pytest.approx(0.058, rel=0.02)
    assert row["gains"]["ki"] == pytest.approx(0.83, rel=0.02)
    pred, sim = row["predicted"], row["simulated"]
    assert pred["rise_time_s"] == pytest.approx(0.015, abs=0.0015)
    assert pred["settling_time_s"] == pytest.approx(0.122, abs=0.006)
    assert pred["overshoot_percent"] == pytest.approx(22.0, abs=1.5)
    assert sim["rise_time_s"] == pytest.approx(0.020, abs=0.003)
    assert sim["settling_time_s"] == pytest.approx(0.062, abs=0.010)
    assert sim["overshoot_percent"] == pytest.approx(7.0, abs=2.0)
    assert row["rms_difference_rad_s"] < 0.1  # measured 0.066
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["joints"][0]["gains"]["kp"] == pytest.approx(row["gains"]["kp"])
    assert (tmp_path / "step_responses.png").stat().st_size > 10_000


def test_design_pid_lumped_step_gives_the_published_figures(tmp_path):
    """docs/control.md: ``falcon-twin design-pid --mass-model lumped`` (the linear model's
    assumptions) gives the original robot's joint 1 step 14 ms rise, 127 ms settling and 15 %
    overshoot (printed digits; measured 14, 127 ms, 15.3 %); the design itself is the
    realistic run's (kp 0.058, ki 0.83). About 3 s of CPU."""
    m = design_pid.run_experiment(FalconParams.preset("original"), tmp_path, joints=(0,),
                                  mass_model="lumped", plot=False)
    row = m["joints"][0]
    assert row["gains"]["kp"] == pytest.approx(0.058, abs=0.0005)
    assert row["gains"]["ki"] == pytest.approx(0.83, abs=0.005)
    sim = row["simulated"]
    assert sim["rise_time_s"] * 1e3 == pytest.approx(14, abs=0.5)
    assert sim["settling_time_s"] * 1e3 == pytest.approx(127, abs=0.5)
    assert sim["overshoot_percent"] == pytest.approx(15, abs=0.5)

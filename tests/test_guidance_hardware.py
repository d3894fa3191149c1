"""The guidance controller unchanged on the hardware path: the emulated board (real firmware
under simavr) driving the MuJoCo plant, perforations marked by a pedal instead of the simulated
operator. With the prototype's single-channel encoders the estimate drifts under gravity (see
the docs), so this checks the plumbing and the pedal, not the targeting error."""

from __future__ import annotations

import pytest

from falcon_twin import FalconParams
from falcon_twin.cli import main
from falcon_twin.experiments.guidance import run_on_backend, timed_pedal
from falcon_twin.guidance.plan import twelve_core
from falcon_twin.logs import RunLog


@pytest.mark.slow
def test_guidance_runs_on_the_emulated_board_with_a_pedal(tmp_path):
    p = FalconParams.preset("original")
    plan = twelve_core(params=p).subset(1)
    run = run_on_backend(p, plan, "guidance", "hil", pedal=timed_pedal(0.3), max_duration=1.0,
                         log_path=tmp_path / "run.csv")
    assert run.completed and list(run.perforation_index) == [0]
    assert run.perforation_time[0] == pytest.approx(0.3, abs=0.011)
    log = RunLog.load(tmp_path / "run.csv")
    assert log.backend == "hil" and len(log) > 10


def test_guidance_on_a_missing_serial_port_is_a_clear_error(capsys, tmp_path):
    rc = main(["guidance", "--backend", "serial", "--port", "/dev/no-such-board",
               "--targets", "1", "--pedal-period", "1", "--out", str(tmp_path)])
    assert rc == 2
    assert "cannot open serial port '/dev/no-such-board'" in capsys.readouterr().err


def test_hardware_path_runs_one_robot_and_mode(capsys, tmp_path):
    rc = main(["guidance", "--backend", "hil", "--robot", "original", "--robot", "optimized",
               "--out", str(tmp_path)])
    assert rc == 2 and "one --robot and one --mode" in capsys.readouterr().err

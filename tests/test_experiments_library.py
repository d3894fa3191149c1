"""The experiments as library functions (``falcon_twin.experiments``): called without the CLI,
they return what the commands print and write, refuse bad input by argument name, and no
application layer imports them."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from falcon_twin.params import FalconParams

ROOT = Path(__file__).resolve().parents[1]
#: the layers below the experiments; none of them may import falcon_twin.experiments
LOWER = ("control", "envs", "guidance", "optimize", "twin", "replay", "backends", "plant",
         "model", "data", "plots")
#: the one arrow left, owned by the envs area (the hand-tuned gains move to control/)
KNOWN = {"falcon_twin/envs/gains.py", "falcon_twin/envs/gain_tuning_v0.py"}


def test_no_lower_layer_imports_the_experiments():
    pattern = re.compile(r"^\s*(from falcon_twin\.experiments\b|import falcon_twin\.experiments"
                         r"|from falcon_twin import experiments)", re.M)
    offenders = sorted(
        str(p.relative_to(ROOT)) for layer in LOWER
        for p in (ROOT / "falcon_twin" / layer).rglob("*.py") if pattern.search(p.read_text()))
    assert set(offenders) <= KNOWN, offenders


def test_the_experiments_package_parses_no_command_line():
    for p in (ROOT / "falcon_twin" / "experiments").glob("*.py"):
        assert "argparse" not in p.read_text(), p.name


def test_write_json_is_strict(tmp_path):
    from falcon_twin.experiments.results import write_json

    path = write_json(tmp_path / "m.json", {"a": np.float32(1.5), "b": [np.nan, np.inf],
                                            "c": np.arange(2)})
    data = json.loads(path.read_text(),
                      parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert data == {"a": 1.5, "b": [None, None], "c": [0, 1]}


def test_optimize_returns_what_it_writes(tmp_path):
    """experiments.optimize.run_experiment on a 2 x 2 grid: the summary it returns is the one
    in summary.json, the rows are report.json's, progress goes only to the stream given."""
    from falcon_twin.data import synthetic_cloud
    from falcon_twin.experiments import optimize

    grid = tmp_path / "g.toml"
    grid.write_text("a = [130, 140]\nb = [140]\nd = [30]\nr = [90]\npv0 = [50]\nz = [100, 150]\n")
    cloud = synthetic_cloud(n_poses=400, n_patients=2)
    stream = io.StringIO()
    res = optimize.run_experiment(FalconParams.preset("original"), grid, cloud, mode="faithful",
                                  refine=0, out=tmp_path / "o", progress=False,
                                  workspace=False, stream=stream)
    assert json.loads((tmp_path / "o" / "summary.json").read_text()) == \
        json.loads(json.dumps(res["summary"]))
    labels = [r["label"] for r in json.loads((tmp_path / "o" / "report.json").read_text())
              ["designs"]]
    assert labels == [r["label"] for r in res["rows"]] == \
        ["original (z=100)", "thesis optimum", "faithful winner"]
    text = stream.getvalue()
    assert "grid pass (faithful, joint ranges off)" in text and "faithful winner" in text
    assert res["fig12"] is None  # no workspace asked for
    report = optimize.format_report(res)
    assert "faithful winner" in report and str(tmp_path / "o" / "index.html") in report


@pytest.mark.parametrize("kwargs, message", [
    ({"mode": "best"}, "mode must be one of faithful, wellposed, both"),
    ({"coverage": 99.0}, r"coverage must be a fraction in \(0, 1\]"),
    ({"refine": -1}, "refine must be >= 0"),
])
def test_optimize_refuses_bad_arguments(tmp_path, kwargs, message):
    from falcon_twin.experiments import optimize

    with pytest.raises(ValueError, match=message):
        optimize.run_experiment(FalconParams.preset("original"), out=tmp_path, **kwargs)


@pytest.mark.parametrize("kwargs, message", [
    ({"designs": 0}, "designs must be >= 1"),
    ({"collapse": 95.0}, r"collapse must be a fraction in \(0, 1\]"),
    ({"force": 0.0}, "force must be positive"),
    ({"spacing": -0.01}, "spacing must be positive"),
])
def test_design_refuses_bad_arguments(tmp_path, kwargs, message):
    from falcon_twin.experiments import design

    with pytest.raises(ValueError, match=message):
        design.run_experiment(FalconParams.preset("original"), out=tmp_path, **kwargs)


def test_excite_refuses_a_backend_it_cannot_record_on(tmp_path):
    from falcon_twin.experiments.sysid import run_excite

    with pytest.raises(ValueError, match="backend must be one of hil, serial"):
        run_excite(FalconParams.preset("original"), tmp_path / "x.csv", backend="sim")
    with pytest.raises(ValueError, match="needs --port"):
        run_excite(FalconParams.preset("original"), tmp_path / "x.csv", backend="serial")


def test_tune_report_names_where_it_ran_and_the_unstable():
    from falcon_twin.experiments.tune import format_report

    heldout = {"rmse_norm_mm": 1.0, "unstable": False}
    robot = {"robot": "original", "evaluations": 2, "tune_seconds": 4.0,
             "evaluations_per_second": 0.5, "optimiser_status": "done",
             "gains": {"kp": 1.0, "ki": 2.0, "kd": 3.0},
             "default_gains": {"kp": 1.0, "ki": 2.0, "kd": 3.0},
             "training_cost_mm": 1.0, "default_training_cost_mm": 2.0,
             "heldout_default": heldout, "heldout_tuned": {**heldout, "unstable": True},
             "heldout_rmse_cut_percent": 0.0, "gains_file": "g.toml"}
    text = format_report({"robots": [robot], "workers": 3, "address": None,
                          "wall_seconds": 5.0, "folder": "out"})
    assert "(3 worker processes)" in text and "UNSTABLE" in text
    assert text.splitlines()[-1] == ("FAILED: the tuned gains of original are unstable on a "
                                     "held-out reference")
    text = format_report({"robots": [robot], "workers": None, "address": "tcp://h:1",
                          "wall_seconds": 5.0})
    assert "(the Dask cluster at tcp://h:1)" in text


@pytest.mark.slow
def test_excite_then_sysid_through_the_commands(tmp_path, capsys):
    """falcon-twin excite on the co-simulation (two episodes) and falcon-twin sysid on its log
    (two optimiser iterations): the library runners behind them write the run log and the
    sysid folder the commands announce."""
    from falcon_twin import cli
    from falcon_twin.logs import RunLog

    log = tmp_path / "excitation.csv"
    assert cli.main(["excite", "--out", str(tmp_path), "--episodes", "2", "--link-delay-ms", "4",
                     "--quiet"]) == 0
    assert f"wrote {log}" in capsys.readouterr().out
    run = RunLog.load(log)
    assert run.meta["backend"] == "hil" and len(run.meta["episodes"]) == 2
    out = tmp_path / "sysid"
    assert cli.main(["sysid", str(log), "--out", str(out), "--max-iters", "2"]) == 0
    text, err = capsys.readouterr()
    assert re.search(r"sysid: +\d+%\|", err), err  # the default: a bar of the iterations
    assert re.search(r"^I_m x[\d.]+, c_d x[\d.]+, coulomb_friction x[\d.]+, delay [\d.]+ ms$",
                     text, re.M), text
    assert "open-loop replay RMSE" in text and "iter:" not in text  # the chatter: in the log
    assert "iter:" in (out / "optimizer.log").read_text()
    FalconParams.load(out / "identified.toml")
    index = (out / "index.html").read_text()
    assert "coulomb_friction" in index and "link delay [ms]" in index

"""scripts/docs_figures.py: the tables the docs publish are written from metrics.json files."""

import json
import math

import pytest
from repo_scripts import ROOT, docs_figures


def _case(label, status="ok", **extra):
    r = {"case": {"label": label}, "encoder_mode": "quadrature", "status": status}
    if status == "ok":
        r.update(rmse_mm={"x": 0.8237, "y": 0.8244, "z": 9.0307}, lag_mean_s=0.03812)
    r.update(extra)
    return r


def _write(tmp_path, cases):
    res = tmp_path / "results" / "ellipse"
    res.mkdir(parents=True, exist_ok=True)
    (res / "metrics.json").write_text(json.dumps(
        {"backend": "sim", "periods": 1.0, "control_period_s": 0.001, "cases": cases}))
    return tmp_path / "results"


def _page(tmp_path, body="old figures"):
    docs = tmp_path / "docs"
    docs.mkdir(exist_ok=True)
    page = docs / "control.md"
    page.write_text(f"# Control\n\ntext\n\n<!-- figures:ellipse -->\n{body}\n"
                    "<!-- /figures:ellipse -->\n\nafter\n")
    return docs, page


def test_ellipse_block_written_from_metrics_and_check_finds_stale(tmp_path, capsys):
    results = _write(tmp_path, [_case("original P"),
                                _case("original PID single", "failed", reason="e-stop",
                                      time_s=1.25)])
    docs, page = _page(tmp_path)
    args = ["--results", str(results), "--docs", str(docs)]
    assert docs_figures.main([*args, "--check"]) == 1  # the typed figures are stale
    assert "old figures" in page.read_text()
    assert docs_figures.main(args) == 0
    text = page.read_text()
    assert "old figures" not in text and text.startswith("# Control") and "after" in text
    assert "| original P | quadrature | 0.82 / 0.82 / 9.03 | 38.1 |" in text
    assert "| original PID single | quadrature | FAILED: e-stop at 1.25 s | |" in text
    assert docs_figures.main([*args, "--check"]) == 0  # now current
    # a new run with other figures makes the page stale again
    _write(tmp_path, [_case("original P", rmse_mm={"x": 1.0, "y": 1.0, "z": 1.0})])
    assert docs_figures.main([*args, "--check"]) == 1
    capsys.readouterr()


def test_missing_metrics_leaves_the_block_and_says_so(tmp_path, capsys):
    docs, page = _page(tmp_path)
    before = page.read_text()
    assert docs_figures.main(["--results", str(tmp_path / "none"), "--docs", str(docs)]) == 0
    assert page.read_text() == before
    assert "no metrics for block ellipse" in capsys.readouterr().err


def test_unknown_block_and_bad_json_are_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown figures block 'nope'"):
        docs_figures.render("<!-- figures:nope -->x<!-- /figures:nope -->", tmp_path, set())
    results = _write(tmp_path, [])
    (results / "ellipse" / "metrics.json").write_text("{half")
    with pytest.raises(ValueError, match="not JSON"):
        docs_figures.render("<!-- figures:ellipse --><!-- /figures:ellipse -->", results, set())
    (results / "bench_hil.json").write_text('{"command": "benchmarks/bench_hil.py"}')
    with pytest.raises(ValueError, match=r"bench_hil.json: no 'bare' in it: not the metrics"):
        docs_figures.render("<!-- figures:bench-hil --><!-- /figures:bench-hil -->", results,
                            set())


def test_the_docs_blocks_are_known():
    """Every block in docs/ names a table the script can write."""
    for page in (ROOT / "docs").rglob("*.md"):
        for m in docs_figures._BLOCK.finditer(page.read_text()):
            assert m.group("name") in docs_figures.TABLES, (page, m.group("name"))


def test_guidance_table_rows_and_failures():
    ok = {"error_mean_mm": 0.0771, "error_max_mm": 0.1443, "time_per_target_mean_s": 0.96,
          "region_clearance_mm": 0.01, "status": "ok"}
    failed = {"error_mean_mm": None, "status": "failed", "reason": "e-stop (joint speed)"}
    metrics = {"seed": 0, "encoder": "quadrature",
               "robots": {"original": {"modes": {"guidance": ok, "hold": failed}}},
               "checks": {"original": {"transparent_bias_mm": 0.166}}}
    text = docs_figures.guidance_table(metrics, "results/guidance/metrics.json")
    assert "| original | guidance | 0.077 | 0.144 | 0.96 | +0.01 |" in text
    assert "| original | hold | FAILED: e-stop (joint speed) | | | |" in text
    assert "original 0.17 mm" in text and "operator seed 0" in text


def test_tune_table_rows():
    r = {"robot": "original", "gains": {"kp": 4935.2, "ki": 79794.1, "kd": 20.0},
         "evaluations": 39, "training_cost_mm": 0.0871, "default_training_cost_mm": 1.898,
         "heldout_default": {"rmse_norm_mm": 1.503}, "heldout_tuned": {"rmse_norm_mm": 0.0861,
                                                                       "unstable": True},
         "heldout_rmse_cut_percent": 94.27,
         "ellipse_default": {"rmse_norm_mm": 0.133}, "ellipse_tuned": {"rmse_norm_mm": 0.095}}
    settings = {"maxfev": 10, "segments": 2, "segment_duration": 1.0, "heldout_duration": 2.0,
                "ellipse_duration": None, "seed": 0}
    text = docs_figures.tune_table({"robots": [r], "settings": settings}, "m.json")
    assert ("| original | 4935 N/m, 79794 N/(m s), 20.0 N s/m | 39 | 1.90 -> 0.0871 "
            "| 1.50 -> 0.0861 (94 % less), FAILED: unstable | 0.133 -> 0.0950 |") in text
    assert ("`falcon-twin tune --maxfev 10 --segments 2 --segment-duration 1 "
            "--heldout-duration 2 --seed 0 --ellipse-duration 0`") in text
    settings["ellipse_duration"] = 4 * math.pi  # the default, one turn: not spelled out
    text = docs_figures.tune_table({"robots": [r], "settings": settings}, "m.json")
    assert "--seed 0`" in text


def test_sysid_table_rows_and_the_published_block_parses():
    m = {"factors": {"frictionloss": 1.2961, "armature": 0.7938, "damping": 1.4934},
         "delay_ms": 9.12, "residual_rms_rad": {"before": 0.0042, "after": 0.00131},
         "truth": {"factors": {"frictionloss": 1.3, "armature": 0.8, "damping": 1.4},
                   "link_delay_ms": 8.0},
         "acceptance": {"pipeline_latency_ms": 11.1, "seed": 1, "max_iters": 12},
         "episodes_fitted": [[0, 1]] * 16, "episodes_rejected": [],
         "comparison": {"rmse_before_deg": 6.19, "rmse_after_deg": 0.573, "improvement": 10.8}}
    text = docs_figures.sysid_table(m, "results/sysid_acceptance/sysid.json")
    assert "| coulomb_friction factor | 1.30 | 1.296 | -0.3 % |" in text
    assert "| I_m factor | 0.80 | 0.794 | -0.8 % |" in text
    assert "| c_d factor | 1.40 | 1.493 | +6.7 % |" in text
    assert "| delay | 8 ms link, whole pipeline measured 11.1 ms | 9.1 ms | |" in text
    assert "| fit residual (encoder angles) | | 4.20 -> 1.31 mrad | |" in text
    assert "| replay RMSE, nominal -> identified | | 6.19 -> 0.57 deg (10.8x) | |" in text
    assert "16 episodes fitted, 0 left out" in text
    rows = docs_figures.table_rows(text)
    assert [r[0] for r in rows][:3] == list(docs_figures.SYSID_ROWS.values())


def test_published_blocks_are_found_and_their_tables_parse():
    """The tests that compare fresh runs with the docs read these blocks (tests/test_demo.py,
    tests/test_sysid.py)."""
    rows = docs_figures.table_rows(docs_figures.published("ellipse"))
    assert len(rows) == 6 and all(len(r) == 4 for r in rows)
    assert {r[0] for r in docs_figures.table_rows(docs_figures.published("sysid"))} >= \
        set(docs_figures.SYSID_ROWS.values())
    with pytest.raises(LookupError, match="figures:nope"):
        docs_figures.published("nope")


def test_optimize_table_is_the_report_of_falcon_twin_optimize(tmp_path):
    """The block is report.json's designs as report.txt prints them, inside a text fence."""
    from falcon_twin.data import default_cloud_xyz
    from falcon_twin.optimize.report import design_row, write_report
    from falcon_twin.params import FalconParams

    rows = [design_row("original (z=100)", FalconParams.preset("original"), 0.100,
                       default_cloud_xyz()[::50], workspace=False)]
    path = write_report(rows, tmp_path / "report.json", header="SYNTHETIC cloud: test\ngrid")
    text = docs_figures.optimize_table(json.loads(path.read_text()), "r.json")
    assert text.startswith("Generated by `scripts/docs_figures.py` from `r.json` "
                           "(`falcon-twin optimize` on the SYNTHETIC cloud: test):")
    fence = text.split("```text\n")[1].split("```")[0]
    assert fence.rstrip("\n") == path.with_suffix(".txt").read_text().split("\n\n", 1)[1] \
        .rstrip("\n")


def test_bench_optimize_table_names_the_run_and_its_load():
    """A machine-dependent figure says which run and under what load it was measured."""
    p = {"joint_limits": False, "wall_s": 18.85, "cpu_s": 8.55, "cpu_per_thread_s": 4.27,
         "reference_estimate_s": 8290.0, "goal_wall_s": 8.0}
    m = {"command": "benchmarks/bench_optimize.py", "date": "2026-12-17T05:40:07+00:00",
         "cpu_count": 2, "load_average_start": [6.86, 5.0, 4.0],
         "load_average_end": [7.31, 5.5, 4.1],
         "goals": [{"figure": "full Table 2, faithful pass, wall time", "value": 18.85,
                    "goal": 8.0, "op": "<=", "unit": "s", "met": False}],
         "threads": 2, "kernel_evals_per_cpu_s": 1.94e8,
         "kernel_evals_per_s": 7.7e7, "reference_evals_per_s": 2.59e5, "ratio": 297.3,
         "reference_sets": 240, "counts_equal": True, "max_rel_cost_difference": 1.9e-12,
         "table2_faithful": p}
    text = docs_figures.bench_optimize_table(m, "results/bench_optimize.json")
    assert text.startswith(
        "Generated by `scripts/docs_figures.py` from `results/bench_optimize.json`: one run of "
        "`.venv/bin/python benchmarks/bench_optimize.py` on 2026-12-17 05:40 UTC (2 CPUs, load "
        "average 6.9 at its start and 7.3 at its end; ")
    assert "Kernel on 2 threads:" in text
    assert "| kernel / reference (wall) | 297x |" in text
    assert ("| full Table 2, faithful pass | 18.9 s wall (FAILED) (goal 8 s), 8.6 s CPU = 4.3 s "
            "per thread; the reference would need 8.3e+03 s |") in text
    assert "- full Table 2, faithful pass, wall time: 18.9 s, goal <= 8 s: **NOT met**" in text
    old = {k: v for k, v in m.items() if k not in ("command", "load_average_start", "date")}
    header = docs_figures.bench_header(old, "x")
    assert "command not recorded" in header and "load not recorded" in header


def test_goal_lines_units_and_verdicts():
    m = {"goals": [{"figure": "whole loop", "value": 29.24, "goal": 25.0, "op": ">=",
                    "unit": "x real time", "met": True},
                   {"figure": "closed loop", "value": 812.4, "goal": 1000.0, "op": ">=",
                    "unit": "/s", "met": False},
                   {"figure": "fraction", "value": 0.2934, "goal": 0.7, "op": ">=", "unit": "",
                    "met": False}]}
    assert docs_figures.goal_lines(m) == [
        "", "Goals:", "", "- whole loop: 29.2x real time, goal >= 25x real time: met",
        "- closed loop: 812/s, goal >= 1000/s: **NOT met**",
        "- fraction: 0.293, goal >= 0.7: **NOT met**"]
    assert docs_figures.goal_lines({"goals": []}) == []


def test_every_benchmark_block_is_generated_not_typed():
    """docs/benchmarks.md holds a generated block for every benchmark's JSON, and no block
    body there is anything but what its renderer writes (the text starts with the
    generator's line or is the placeholder of a benchmark not yet run)."""
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    names = {m.group("name") for m in docs_figures._BLOCK.finditer(page)}
    assert names >= {n for n, (rel, _) in docs_figures.TABLES.items()
                     if rel.startswith("bench_")}
    for m in docs_figures._BLOCK.finditer(page):
        body = m.group("body").strip()
        assert body.startswith("Generated by `scripts/docs_figures.py` from `results/bench_") \
            or body.startswith("(run `.venv/bin/python scripts/docs_figures.py`"), body[:200]


def test_observer_table_cells():
    runs = [{"task": "hold", "label": "quad", "est_max_mm": 0.19, "track_max_mm": 4.731,
             "track_after_0.2_mm": 4.65, "track_after_1_mm": 0.561},
            {"task": "ellipse", "label": "quad", "est_max_mm": 0.214, "track_rmse_mm": 0.16,
             "track_max_mm": 0.62},
            {"task": "hold", "label": "latch", "est_max_mm": 112.6,
             "failed": "estimate lost: 10.1 mm off the plant at t = 0.016 s"},
            {"task": "ellipse", "label": "latch", "est_max_mm": 112.9,
             "failed": "e-stop at t = 1.810 s: platform position unknown"}]
    text = docs_figures.observer_table({"runs": runs, "targets": 3, "backend": "hil",
                                        "robot": "original", "control_period_s": 0.002,
                                        "hold_s": 10.0, "periods": 1.0}, "o.json")
    assert "| quad | 0.214 | 4.73 / 4.65 / 0.56 | 0.16 / 0.62 |" in text
    assert ("| latch | 113 | FAILED at 0.016 s: estimate lost: 10.1 mm off the plant "
            "| FAILED at 1.81 s: e-stop: platform position unknown |") in text


def test_cosim_and_pipeline_tables():
    ok = {"status": "ok", "rmse_mm": {"x": 0.801, "y": 0.92, "z": 9.19},
          "max_estimate_error_mm": 0.31}
    m = {"periods": 0.5, "pid_ratio": 0.962,
         "guidance": {"status": "ok", "targets": 4, "error_mean_mm": 0.0971},
         "sim_guidance": {"status": "failed", "targets": 4, "reason": "target missed"},
         "ellipse": {"original P": ok, "original PID": {"status": "failed", "time_s": 1.234,
                                                         "reason": "e-stop"}},
         "sim_ellipse": {"original P": ok},
         "pipeline": {"0": {"compare_s": 1.59e-3, "records_s": 2.2e-3,
                            "positions_lag_s": -1.02e-3}}}
    text = docs_figures.cosim_table(m, "a.json")
    assert "| guidance, first 4 targets, mean error | 0.097 mm | FAILED: target missed |" in text
    assert "| ellipse P, PID e-stops | PID at 1.23 s | none | none |" in text
    assert "| ellipse P RMSE x, y, z | 0.80, 0.92, 9.19 mm | 0.80, 0.92, 9.19 mm |  |" in text
    assert "| ellipse PID RMSE x, y, z | FAILED: e-stop |  | within 2x (0.96x) |" in text
    assert "| up to 0.31 mm | up to 0.31 mm | 0.5 mm |" in text
    text = docs_figures.pipeline_table(m, "a.json")
    assert "| 0 ms | 1.59 ms | 2.20 ms | -1.0 ms |" in text

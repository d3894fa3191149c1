"""Plots a person can read (failed runs apart and marked FAILED, legends outside the data),
the results index page, the compare report, and the size of the results on disk."""

import json
import re

import matplotlib
import numpy as np
import pytest

from falcon_twin import FalconParams, kinematics
from falcon_twin.control.gains import HAND_TUNED
from falcon_twin.experiments import ellipse
from falcon_twin.experiments.results import write_index
from falcon_twin.logs import RunLog, RunLogWriter
from falcon_twin.plots.control import tracking_figure, tracking_xy_figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _runs():
    """Two good runs on a 40 mm circle and one that ran away to 95 mm and stopped at 0.6 s."""
    t = np.arange(0, 6, 0.01)
    ref = 0.04 * np.stack([np.cos(t), np.sin(t), 0 * t], axis=-1)
    good = ref + 0.0005 * np.stack([np.sin(3 * t), np.cos(3 * t), 0 * t], axis=-1)
    tb = t[t <= 0.6]
    away = np.stack([tb / 0.6 * 0.095, tb / 0.6 * 0.07, -0.14 * tb], axis=-1)
    return {"A": (t, ref, good), "B": (t, ref, good * 1.01),
            "C runaway": (tb, ref[: len(tb)], away)}


def _lines(ax):
    return [ln.get_label() for ln in ax.get_lines()]


def test_tracking_figure_puts_a_failed_run_in_its_own_row_marked_failed():
    fig = tracking_figure(_runs(), lead_in=2.0, failed={"C runaway": "estimate lost"})
    axes = np.array(fig.axes[:9]).reshape(3, 3)
    titles = [[ax.get_title() for ax in row] for row in axes]
    assert all(t.startswith("FAILED C runaway") for t in titles[2])  # last row, marked
    assert not any("FAILED" in t for row in titles[:2] for t in row)
    # every row on the time axis of the longest run: the stop shows, the lead-in line fits
    for ax in axes.ravel():
        assert ax.get_xlim() == pytest.approx((0.0, 5.99))
    why = axes[2, 0].get_title()
    assert "stopped at t = 0.60 s" in why and "estimate lost" in why
    # the legend is the figure's, outside every axes, and no axes carries one over its data
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in axes.ravel())
    fig.canvas.draw()
    box = fig.legends[0].get_window_extent()
    for ax in axes.ravel():
        assert not box.overlaps(ax.get_window_extent())
    plt.close(fig)
    with pytest.raises(ValueError, match="not in runs"):
        tracking_figure(_runs(), failed={"nope": "x"})


def test_xy_figure_scales_to_the_good_runs_and_draws_the_failed_one_apart():
    fig = tracking_xy_figure(_runs(), failed={"C runaway": "emergency stop"}, lead_in=2.0)
    path_ax, err_ax, failed_ax = fig.axes[:3]
    assert "C runaway" not in " ".join(_lines(path_ax))
    assert "desired" in _lines(path_ax)
    fig.canvas.draw()
    x0, x1 = path_ax.get_xlim()
    assert x1 < 60  # the 95 mm runaway does not stretch the good runs' axes
    assert failed_ax.get_title().startswith("FAILED")
    assert any(lab.startswith("FAILED C runaway") for lab in _lines(failed_ax))
    assert failed_ax.get_xlim()[1] > 90
    assert err_ax.get_yscale() == "log" and "[mm]" in err_ax.get_ylabel()
    plt.close(fig)
    fig = tracking_xy_figure({k: v for k, v in _runs().items() if k != "C runaway"})
    assert len(fig.axes) == 2  # no failed panel when nothing failed
    plt.close(fig)


def test_index_page_lists_plots_and_metrics(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    fig.savefig(tmp_path / "a.png")
    plt.close(fig)
    (tmp_path / "run.csv.gz").write_bytes(b"x")
    (tmp_path / "metrics.json").write_text("{}")
    page = write_index(tmp_path, title="demo <test>",
                       metrics={"status": "failed", "backend": "sim", "gains": {"kp": 200.0}},
                       tables={"cases": [{"case": "ok one", "status": "ok", "rmse": 0.123456},
                                         {"case": "bad one", "status": "failed",
                                          "reason": "emergency stop"}]}).read_text()
    assert '<img src="a.png"' in page and "demo &lt;test&gt;" in page
    assert 'href="run.csv.gz"' in page and 'href="metrics.json"' in page
    assert "0.1235" in page and "kp 200" in page
    rows = re.findall(r"<tr[^>]*>.*?</tr>", page, flags=re.S)
    bad = [r for r in rows if "bad one" in r]
    assert len(bad) == 1 and 'class="failed"' in bad[0] and "FAILED" in bad[0]
    # one wide record (many fields, nested): one row per field, deep structures left out
    wide = {f"f{k}": float(k) for k in range(20)} | {"deep": {"a": {"b": 1}, "c": list(range(9))}}
    page = write_index(tmp_path, title="wide", tables={"robots": [wide]}).read_text()
    assert "<tr><th>f19</th>" in page and "<th>deep.a</th><td>b 1</td>" in page
    assert "deep.c" not in page  # a series: left to metrics.json
    with pytest.raises(ValueError, match="plots not in"):
        write_index(tmp_path, title="x", plots=["missing.png"])


def _log(path, t, theta1, **meta):
    params = FalconParams.preset("original")
    with RunLogWriter(path, params, backend=meta.pop("backend", "sim"), **meta) as w:
        for k in range(len(t)):
            w.append(time=t[k], mode="pwm", command=np.zeros(3), counts=np.zeros(3),
                     theta1=theta1[k], theta1_dot=np.zeros(3))
    return RunLog.load(path)


def test_compare_report_names_the_cases_and_shows_both_errors(tmp_path):
    from falcon_twin.twin.compare import compare, write_report
    from falcon_twin.workspace import home_position

    params = FalconParams.preset("original")
    t = np.arange(0, 3, 0.002)
    home = home_position(params)

    def path(tt):
        return home + 0.02 * np.stack([np.sin(2 * tt), np.cos(3 * tt) - 1, 0 * tt], axis=-1)

    th, th_late = (kinematics.inverse(params, path(tt)).theta1 for tt in (t, t - 0.02))
    sim = _log(tmp_path / "sim.csv.gz", t, th, backend="sim",
               case={"label": "original PID", "kp": 200.0, "kd": 20.0, "ki": 2000.0},
               encoder_mode="quadrature")
    real = _log(tmp_path / "real.csv.gz", t, th_late, backend="hil",
                gains={"kp": 150.0}, experiment="ellipse")
    r = compare(sim, real)
    assert r.rmse_xyz < 0.5 * r.rmse_xyz_unaligned  # the alignment matters here
    page = write_report(r, tmp_path / "out", sim_meta=sim.meta, real_meta=real.meta).read_text()
    for text in ("original PID", "kp 200, kd 20, ki 2000", "kp 150", "hil", "quadrature",
                 "RMSE unaligned", "RMSE aligned", "max |error| unaligned"):
        assert text in page, text
    row = re.search(r"<tr><th>platform \[mm\]</th>(.*?)</tr>", page).group(1)
    cells = [float(c) for c in re.findall(r"<td>([-0-9.e+]+)</td>", row)]
    assert cells[0] == pytest.approx(r.rmse_xyz_unaligned * 1e3, rel=1e-3)
    assert cells[1] == pytest.approx(r.rmse_xyz * 1e3, rel=1e-3)
    saved = json.loads((tmp_path / "out" / "compare.json").read_text())
    assert saved["sim_case"]["label"] == "original PID" and saved["real_case"]["backend"] == "hil"


def test_cloud_plot_colours_by_patient_or_exam_time(tmp_path, monkeypatch):
    from falcon_twin.data import PoseCloud, synthetic_cloud
    from falcon_twin.data import plot as cloud_plot

    c0 = synthetic_cloud(n_poses=600, n_patients=3)
    # exams on one clock, one after the other (a tracker export of a whole day)
    cloud = PoseCloud(c0.time + 1000.0 * c0.patient, c0.position, c0.quaternion, c0.patient,
                      c0.synthetic, c0.description)
    figs = []
    monkeypatch.setattr(cloud_plot.plt, "close", figs.append)  # keep the figures to look at
    cloud_plot.plot_cloud(cloud, tmp_path / "p.png")
    cloud_plot.plot_cloud(cloud, tmp_path / "t.png", color_by="exam_time")
    by_patient, by_time = figs
    labels = [t.get_text() for t in by_patient.legends[0].get_texts()]
    assert sum(lab.startswith("patient ") for lab in labels) == 3
    ax = by_time.axes[0]
    c = np.asarray(ax.collections[0].get_array())
    for i in cloud.patients:  # every exam from its own start
        sel = cloud.patient == i
        np.testing.assert_allclose(c[sel], cloud.time[sel] - cloud.time[sel].min())
    assert c.max() < 1000.0
    assert "within the patient's exam" in by_time.axes[-1].get_ylabel()
    with pytest.raises(ValueError, match="color_by must be one of"):
        cloud_plot.plot_cloud(cloud, tmp_path / "x.png", color_by="rainbow")


def test_fig12_draws_the_cloud(tmp_path, monkeypatch):
    from falcon_twin import workspace
    from falcon_twin.plots import workspace as ws_plot

    params = FalconParams.preset("original")
    ws = workspace.sample(params, spacing=0.02)
    cloud = ws.home + np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # one inside, one far out
    figs = []
    monkeypatch.setattr(ws_plot.plt, "close", figs.append)
    ws_plot.plot_workspaces([ws], tmp_path / "fig12.png", clouds=[cloud])
    labels = [t.get_text() for t in figs[0].legends[0].get_texts()]
    assert any("pose cloud (2 poses, 1 outside the usable workspace)" in lab for lab in labels)
    with pytest.raises(ValueError, match="one entry per workspace"):
        ws_plot.plot_workspaces([ws], tmp_path / "x.png", clouds=[])


def _demo_bytes(folder) -> int:
    return sum(p.stat().st_size for p in folder.iterdir() if p.is_file())


def test_demo_results_stay_small_and_load(tmp_path):
    """One short case of the demo: a gzip run log only (no npz), read back by RunLog, replay
    and compare; its bytes per row bound the full demo (every default case, one period)
    under 10 MB."""
    from falcon_twin.replay.replay import log_angles
    from falcon_twin.twin.compare import compare

    case = ellipse.Case("original PID", "original", **{k: HAND_TUNED[k]
                                                       for k in ("kp", "kd", "ki")})
    m = ellipse.run_experiment(tmp_path, cases=[case], periods=0.1)
    logs = sorted(p.name for p in tmp_path.iterdir() if p.suffix in (".gz", ".csv", ".npz"))
    assert logs == ["original_PID.csv.gz"]
    log = RunLog.load(tmp_path / "original_PID.csv.gz")
    steps = m["cases"][0]["steps"]
    assert len(log) == steps
    assert log_angles(log).shape == (steps, 3)  # the replay reads it
    assert compare(log, log).rmse_xyz < 1e-6  # and compare (a log against itself)
    per_row = (tmp_path / "original_PID.csv.gz").stat().st_size / steps
    period = ellipse.thesis_ellipse(FalconParams.preset("original")).period
    rows = (ellipse.LEAD_IN + period) / 1e-3  # one full case of the demo at 1 ms
    n_cases = len(ellipse.default_cases())
    estimate = n_cases * per_row * rows + 2e6  # plots, metrics and index: under 1 MB today
    assert estimate < 10e6, f"{estimate / 1e6:.1f} MB"


@pytest.mark.slow
def test_the_full_demo_writes_under_10_mb(tmp_path):
    ellipse.demo(tmp_path)
    assert (tmp_path / "index.html").is_file() and (tmp_path / "metrics.json").is_file()
    assert _demo_bytes(tmp_path) < 10e6, f"{_demo_bytes(tmp_path) / 1e6:.1f} MB"
    for p in tmp_path.glob("*.csv.gz"):
        assert len(RunLog.load(p)) > 10


def test_guidance_paths_mark_a_failed_run_and_share_one_legend(tmp_path, monkeypatch):
    """The hold mode on the prototype's single-channel encoders misses its target (a real
    failure of the run, not a staged one): its panels are titled FAILED with the reason;
    one legend for the figure, outside the panels, naming every mode's path."""
    from falcon_twin.experiments.guidance import run_one
    from falcon_twin.guidance import plots as gplots
    from falcon_twin.guidance.plan import twelve_core

    p = FalconParams.preset("original")
    plan = twelve_core(params=p).subset(1)
    runs = {"transparent": run_one(p, plan, "transparent"),
            "hold": run_one(p, plan, "hold", encoder="single")}
    assert runs["transparent"].outcome()["status"] == "ok"
    assert runs["hold"].outcome()["status"] == "failed"
    figs = []
    monkeypatch.setattr(gplots.plt, "close", figs.append)
    gplots.plot_paths(runs, tmp_path / "paths.png")
    (fig,) = figs
    axes = np.array(fig.axes).reshape(2, 2)
    assert all(ax.get_title().startswith("FAILED original / hold") for ax in axes[1])
    assert not any("FAILED" in ax.get_title() for ax in axes[0])
    assert "not reached" in axes[1, 0].get_title()
    assert all(ax.get_legend() is None for ax in axes.ravel()) and len(fig.legends) == 1
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {"probe path, transparent", "probe path, hold", "targets"} <= set(labels)

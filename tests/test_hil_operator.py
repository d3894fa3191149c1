"""The operator's hand on the co-simulation: an external force on the MuJoCo plant's platform
(``xfrc_applied``, as on SimBackend), which the firmware only sees through the encoders."""

import numpy as np
import pytest

from falcon_twin import FalconParams
from falcon_twin.backends.hil import CoSimulation, CoSimulationError, build_cosim
from falcon_twin.control.gains import HAND_TUNED
from falcon_twin.plant import Plant

PARAMS = FalconParams.preset("original")


@pytest.fixture(scope="module", autouse=True)
def built():
    try:
        build_cosim()
    except Exception as exc:  # missing Debian packages: say which, never pass silently
        pytest.fail(f"firmware/co-simulation build failed (make test installs the toolchain): "
                    f"{exc}")


def _replay(history, force):
    """The motor angles of a lone plant (MuJoCo's steps and the plant's loop projection, which
    the fall onto the stops triggers) driven by the recorded duties with ``force`` on the
    platform body."""
    plant = Plant(PARAMS, encoder="quadrature", pwm="ideal", fast=False)
    plant.apply_force(force)
    out = []
    for _, duty, _theta in history:
        plant.write(duty)
        out.append(plant.step(1).theta1)
    return np.array(out)


def test_external_force_is_the_plants_xfrc_applied():
    force = np.array([3.0, -2.0, 4.0])  # N, a hand pushing the platform
    cosim = CoSimulation(PARAMS)
    cosim.record = True
    with pytest.raises(CoSimulationError, match="not started"):
        cosim.apply_force(force)
    with cosim:
        with pytest.raises(ValueError, match="finite"):
            cosim.apply_force([1.0, np.nan, 0.0])
        cosim.apply_force(force)
        for _ in range(300):  # 0.3 s, the firmware idle (no host): motors off
            cosim.step()
        pushed = np.array([h[2] for h in cosim.history])
    # the co-simulated plant is the model with that force on the platform body, exactly
    np.testing.assert_array_equal(_replay(cosim.history, force), pushed)
    # and the force matters: without it the legs end elsewhere
    free = _replay(cosim.history, np.zeros(3))
    assert np.abs(free[-1] - pushed[-1]).max() > 0.01  # rad


@pytest.mark.slow
def test_guidance_on_the_cosimulation_reaches_the_first_four_targets():
    """Issue 12 acceptance: quadrature build, the simulated operator pushing the MuJoCo plant,
    mean targeting error on the first four targets of the 12-core plan, measured on the plant's
    truth: the issue's goal 1 mm, bounded at 0.3 mm (0.54 mm when written; 0.097 mm measured
    on 2026-12-17, docs/twin.md)."""
    from falcon_twin.experiments.guidance import _plan_for, run_on_backend, run_one

    plan, regions = _plan_for(PARAMS, None, 4)
    run = run_on_backend(PARAMS, plan, "guidance", "hil", encoder="quadrature", regions=regions)
    m = run.metrics()
    assert m["encoder_mode"] == "quadrature" and m["measured_on"] == "truth"
    assert m["status"] == "ok", m.get("reason")
    assert m["perforations"] == 4 and m["error_mean_mm"] < 0.3
    assert m["peak_operator_force_N"] > 1.0  # the hand really pushed the plant
    # docs/twin.md's figures: 0.097 mm on the co-simulation, 0.058 mm on the simulator
    assert m["error_mean_mm"] == pytest.approx(0.097, abs=0.01)
    sim = run_one(PARAMS, plan, "guidance", encoder="quadrature", regions=regions).metrics()
    assert sim["error_mean_mm"] == pytest.approx(0.058, abs=0.005)


@pytest.mark.slow
def test_ellipse_on_the_cosimulation_meets_the_acceptance():
    """Issue 12 acceptance: quadrature build, P, PD and PID on the original robot without
    e-stop; PID's RMSE within 2x of the simulator's (bounded at 1.3x: measured 0.90, 1.05,
    0.93x on x, y, z); the estimate within 0.5 mm of the truth (measured 0.31, 0.20, 0.21 mm).
    At the co-simulation's 2 ms control period (at 1 ms the loops oscillate and P e-stops)."""
    from falcon_twin.experiments import ellipse

    g = HAND_TUNED
    cases = [ellipse.Case("P", "original", g["kp"]),
             ellipse.Case("PD", "original", g["kp"], kd=g["kd"]),
             ellipse.Case("PID", "original", g["kp"], kd=g["kd"], ki=g["ki"])]
    hil = {c.label: ellipse.run_case(c, PARAMS, backend="hil", periods=0.5,
                                           control_period=2e-3)[1] for c in cases}
    for label, m in hil.items():
        assert m["status"] == "ok", (label, m.get("reason"))
        assert m["max_estimate_error_mm"] <= 0.5, label
    sim = {c.label: ellipse.run_case(c, PARAMS, periods=0.5)[1] for c in (cases[0], cases[2])}
    for axis in "xyz":
        assert hil["PID"]["rmse_mm"][axis] <= 1.3 * max(sim["PID"]["rmse_mm"][axis], 0.05), axis
    # docs/twin.md's table, mm: RMSE x, y, z (P to 0.02 mm, 0.1 on its z; PID to 0.01 mm) and
    # the estimates' worst error (to 0.02 mm)
    published = {("hil", "P"): (0.80, 0.92, 9.19), ("sim", "P"): (0.99, 0.97, 9.81),
                 ("hil", "PD"): (0.77, 0.89, 9.21),
                 ("hil", "PID"): (0.09, 0.10, 0.08), ("sim", "PID"): (0.10, 0.10, 0.09)}
    for (where, label), want in published.items():
        got = (hil if where == "hil" else sim)[label]["rmse_mm"]
        tol = (0.02, 0.02, 0.1) if label in ("P", "PD") else (0.01,) * 3
        for axis, w, t in zip("xyz", want, tol, strict=True):
            assert got[axis] == pytest.approx(w, abs=t), (where, label, axis, got)
    for cases, label, want in ((hil, "P", 0.31), (hil, "PD", 0.20), (hil, "PID", 0.21),
                               (sim, "P", 0.04), (sim, "PID", 0.05)):
        assert cases[label]["max_estimate_error_mm"] == pytest.approx(want, abs=0.02), label
    # the PID RMSE ratio co-simulation / simulator (norm over the axes), published 0.96x
    ratio = (np.linalg.norm(list(hil["PID"]["rmse_mm"].values()))
             / np.linalg.norm(list(sim["PID"]["rmse_mm"].values())))
    assert ratio == pytest.approx(0.96, abs=0.03)


#: docs/twin.md's table, ms: (compare, the co-simulation's records, positions' lag) at link
#: delay 0 and 8 ms
PUBLISHED_PIPELINE_MS = ((1.59, 2.20, -1.0), (9.82, 10.40, -6.7))


@pytest.mark.slow
def test_compare_finds_the_pipeline_delay_of_the_cosimulation(tmp_path):
    """Issue 12 acceptance: compare of the simulator's and the co-simulation's PID ellipse logs
    (half a turn, quadrature build) reports the co-simulation's pipeline delay within 1 ms of
    the one measured from the co-simulation's own records (the issue's goal: 2 ms); with 8 ms
    more on the link too, so that an estimator blind to the latency fails. (Measured on
    2026-12-17: reference 2.20 and 10.40 ms, compare 1.59 and 9.82 ms; the positions' lag -1.0
    and -6.7 ms. Written earlier: reference 3.2 and 10.7 ms, compare 2.8 and 10.1 ms.)"""
    from falcon_twin.experiments import ellipse
    from falcon_twin.logs import RunLog
    from falcon_twin.twin.compare import compare
    from falcon_twin.twin.delay import pipeline_reference

    g = HAND_TUNED
    case = ellipse.Case("PID", "original", g["kp"], kd=g["kd"], ki=g["ki"])
    assert ellipse.run_case(case, PARAMS, periods=0.5, log_path=tmp_path / "sim.csv")[1][
        "status"] == "ok"
    sim = RunLog.load(tmp_path / "sim.csv")
    found = []
    for link_delay in (0.0, 0.008):
        rec = {}

        def record(robot, rec=rec):
            robot.cosim.record = True
            rec["cosim"] = robot.cosim

        path = tmp_path / f"hil_{link_delay * 1e3:.0f}.csv"
        m = ellipse.run_case(case, PARAMS, backend="hil", periods=0.5, control_period=2e-3,
                             log_path=path, on_backend=record, link_delay=link_delay)[1]
        assert m["status"] == "ok", m.get("reason")
        ref = pipeline_reference(rec["cosim"])
        assert ref.actuation[0] > link_delay and ref.sensing[0] > 0
        r = compare(sim, RunLog.load(path))
        assert r.pipeline_delay is not None and r.pipeline_method
        found.append((r.pipeline_delay, ref.total[0], r.delay))
        assert abs(r.pipeline_delay - ref.total[0]) <= 1e-3, (link_delay, r.pipeline_delay,
                                                               ref.to_dict())
    # docs/twin.md's pipeline-delay table (these settings): compare, the records' total and
    # the positions' lag per link delay, to a fifth of a millisecond (the lag to 0.5 ms)
    for (est, total, lag), want in zip(found, PUBLISHED_PIPELINE_MS, strict=True):
        assert est * 1e3 == pytest.approx(want[0], abs=0.2), (found, want)
        assert total * 1e3 == pytest.approx(want[1], abs=0.2), (found, want)
        assert lag * 1e3 == pytest.approx(want[2], abs=0.5), (found, want)
    # the added link delay shows in the estimate as in the reference (measured 0.03 ms apart)
    assert abs((found[1][0] - found[0][0]) - (found[1][1] - found[0][1])) <= 0.5e-3, found

"""The simulated operator, the plan runner on the simulator, the fuzzed forbidden regions, and
the end-to-end claim: guidance below 1 mm mean error while transparent shows the operator's
bias."""

import json
from pathlib import Path

import numpy as np
import pytest

from falcon_twin import cli
from falcon_twin.backends.sim import SimBackend
from falcon_twin.experiments.guidance import run_one
from falcon_twin.guidance import (
    ForbiddenWalls,
    GuidanceController,
    GuidanceField,
    OperatorConfig,
    PlatformForce,
    SimulatedOperator,
    force_capacity,
    make_controller,
    run_plan,
    twelve_core,
)
from falcon_twin.params import FalconParams
from falcon_twin.regions import Box, HalfSpace, Sphere

DT = 1e-3
#: the designer's pick (``falcon-twin design``, models/README.md), driven like the presets
DESIGN_PICK = Path(__file__).resolve().parents[1] / "models" / "designs" / "pick.toml"


# -- the operator, without physics ---------------------------------------------------------
def _drive_operator(op, x_of_t, duration):
    forces, events = [], []
    t = 0.0
    op.reset(0.0, x_of_t(0.0))
    while t < duration and not op.done:
        F, ev = op.update(t, x_of_t(t), np.zeros(3), DT)
        forces.append(F)
        if ev is not None:
            events.append(ev)
        t += DT
    return np.array(forces), events


def test_operator_is_seeded_and_aims_with_its_bias():
    targets = np.array([[0.0, 0.0, 0.12], [0.01, 0.0, 0.12]])
    cfg = OperatorConfig(aim_scatter=0.0)
    a = SimulatedOperator(targets, np.random.default_rng(5), cfg)
    b = SimulatedOperator(targets, np.random.default_rng(5), cfg)
    fa, _ = _drive_operator(a, lambda t: targets[0], 0.5)
    fb, _ = _drive_operator(b, lambda t: targets[0], 0.5)
    assert np.array_equal(fa, fb)
    assert np.allclose(a.aims, targets + np.asarray(cfg.bias))
    c = SimulatedOperator(targets, np.random.default_rng(6), cfg)
    fc, _ = _drive_operator(c, lambda t: targets[0], 0.5)
    assert not np.array_equal(fa, fc)  # another seed, another tremor


def test_operator_reach_is_minimum_jerk_and_tremor_in_band():
    targets = np.array([[0.02, 0.0, 0.12]])
    cfg = OperatorConfig(aim_scatter=0.0, bias=(0.0, 0.0, 0.0), tremor_rms=0.0)
    op = SimulatedOperator(targets, np.random.default_rng(0), cfg)
    op.reset(0.0, np.array([0.0, 0.0, 0.12]))
    T = op.reach_duration
    assert T == pytest.approx(cfg.reach_base_time + 0.02 / cfg.reach_speed)
    ts = np.linspace(0, T, 201)
    xs = np.array([op.equilibrium(t)[0][0] for t in ts])
    u = ts / T
    assert np.allclose(xs, 0.02 * (10 * u**3 - 15 * u**4 + 6 * u**5), atol=1e-12)
    assert np.all(np.diff(xs) >= 0) and op.equilibrium(0.0)[1][0] == 0.0
    # tremor alone: RMS as configured, spectrum inside 8-12 Hz
    cfg = OperatorConfig(aim_scatter=0.0, bias=(0.0, 0.0, 0.0), tremor_rms=2e-4)
    op = SimulatedOperator(targets[:1] * 0 + [0, 0, 0.12], np.random.default_rng(3), cfg)
    op.reset(0.0, np.array([0.0, 0.0, 0.12]))
    t = np.arange(0, 20.0, DT)
    tremor = np.array([op.tremor(ti)[0] for ti in t])
    rms = np.sqrt((tremor**2).mean(axis=0))
    assert np.allclose(rms, 2e-4, rtol=0.15)
    spec = np.abs(np.fft.rfft(tremor[:, 0])) ** 2
    f = np.fft.rfftfreq(len(t), DT)
    band = (f >= 7.9) & (f <= 12.1)
    assert spec[band].sum() > 0.98 * spec.sum()


def test_operator_force_is_capped_and_it_perforates_every_target():
    targets = np.array([[0.0, 0.0, 0.12], [0.05, 0.0, 0.12], [0.05, 0.05, 0.12]])
    cfg = OperatorConfig(force_limit=3.0)
    op = SimulatedOperator(targets, np.random.default_rng(2), cfg)
    # a probe that never moves: the hand force saturates, the effort builds, and the operator
    # still fires at every target after max_wait
    forces, events = _drive_operator(op, lambda t: np.array([0.0, 0.0, 0.12]), 30.0)
    assert np.linalg.norm(forces, axis=1).max() <= 3.0 * (1 + 1e-12)
    assert [e.index for e in events] == [0, 1, 2] and op.done
    with pytest.raises(ValueError, match="stiffness"):
        OperatorConfig(stiffness=0.0)
    with pytest.raises(ValueError, match="tremor_band"):
        OperatorConfig(tremor_band=(12.0, 8.0))
    with pytest.raises(ValueError, match="unknown operator parameter"):
        OperatorConfig().replace(speed=1.0)
    with pytest.raises(ValueError, match="Generator"):
        SimulatedOperator(targets, 7)


def test_platform_force_needs_a_simulator():
    class NotASim:
        pass

    with pytest.raises(ValueError, match="apply_force"):
        PlatformForce(NotASim())


# -- on the simulator ------------------------------------------------------------------------
def test_runner_with_a_trigger_uses_only_the_backend_interface():
    # No operator: a pedal (trigger) fires every 0.2 s; the controller advances on each.
    p = FalconParams.preset("original")
    plan = twelve_core(params=p).subset(3)
    with SimBackend(p, encoder="quadrature") as be:
        c = make_controller(p, be.control_period, plan, "guidance")
        fired = []

        def pedal(state):
            hit = state.time >= 0.2 * (len(fired) + 1)
            if hit:
                fired.append(state.time)
            return hit

        res = run_plan(be, c, plan, trigger=pedal, max_duration=1.0)
    assert res.completed and list(res.perforation_index) == [0, 1, 2]
    assert np.allclose(res.perforation_time, [0.2, 0.4, 0.6], atol=2e-3)
    assert np.all(np.isnan(res.data["force_operator"]))  # no simulated hand
    # the field alone pulled the probe toward the first target from home
    err0 = np.linalg.norm(res.data["x_true"][0] - plan.positions[0])
    assert np.linalg.norm(res.perforation_xyz[0] - plan.positions[0]) < 0.3 * err0
    with pytest.raises(ValueError, match="exactly one"):
        run_plan(be, c, plan)


def _random_operator_run(robot, seed, duration, capacity_fraction):
    """Random aims in a box around the regions (inside them too), pushed by a hand impedance
    (400 N/m, 10 N s/m) plus random force noise, capped at ``capacity_fraction`` of the force
    the robot can render in every direction at home: a bounded fuzz of operator forces.
    ``robot``: a preset name or a parameter file."""
    p = FalconParams.resolve(robot)
    rng = np.random.default_rng(seed)
    with SimBackend(p, encoder="quadrature") as be:
        state = be.home()
        home = state.platform_xyz.copy()
        regions = [
            Sphere(home + [0.012, 0.0, 0.0], 0.004),
            HalfSpace(home + [0.0, 0.0, 0.012], [0.0, 0.0, -1.0]),
            Box(home + [-0.03, -0.01, -0.01], home + [-0.014, 0.01, 0.01]),
        ]
        walls = ForbiddenWalls(regions)
        c = GuidanceController(p, be.control_period, home[None], walls=walls)
        c.reset(state)
        f_max = capacity_fraction * force_capacity(p, home)
        clear, wall_hits = np.inf, 0
        aim, noise, x_prev = home, np.zeros(3), home
        for k in range(int(duration / be.control_period)):
            if k % 150 == 0:
                aim = home + rng.uniform([-0.03, -0.015, -0.015], [0.022, 0.015, 0.02])
            if k % 20 == 0:
                noise = rng.normal(0.0, 0.3 * f_max, 3)
            v = (state.platform_xyz - x_prev) / be.control_period
            x_prev = state.platform_xyz
            F = 400.0 * (aim - state.platform_xyz) - 10.0 * v + noise
            F *= min(1.0, f_max / max(np.linalg.norm(F), 1e-12))
            be.write(c.update(state))
            be.apply_force(F)
            state = be.step()
            clear = min(clear, walls.clearance(state.platform_xyz))
            wall_hits += bool(np.any(c.telemetry["force_wall"] != 0))
    return clear, wall_hits, c.safety.counts


@pytest.mark.parametrize("robot, seed", [("original", 11), ("optimized", 12),
                                         (str(DESIGN_PICK), 13)])
def test_forbidden_regions_never_entered_under_random_operator_forces(robot, seed):
    clear, wall_hits, safety = _random_operator_run(robot, seed, duration=3.0,
                                                    capacity_fraction=0.6)
    assert wall_hits > 200  # the fuzz did press on the walls
    assert clear >= 0.0, f"a forbidden region was entered by {-clear * 1e3:.2f} mm"
    assert "estop" not in safety


def test_guidance_below_1mm_while_transparent_shows_the_bias():
    p = FalconParams.preset("original")
    plan = twelve_core(params=p).subset(3)
    bias = np.asarray(OperatorConfig().bias)
    free = run_one(p, plan, "transparent", seed=3)
    guided = run_one(p, plan, "guidance", seed=3)
    assert free.completed and guided.completed
    m_free, m_guided = free.metrics(), guided.metrics()
    # measured 0.139 mm guided, 9.12 mm transparent, its mean error vector 14 % off the bias
    # (the full plan's published figures: 0.082 and 8.797 mm, docs/guidance.md)
    assert m_guided["error_mean_mm"] < 0.3
    assert m_free["error_mean_mm"] > 8.0
    vec = np.asarray(m_free["mean_error_vector_mm"]) * 1e-3
    assert np.linalg.norm(vec - bias) < 0.2 * np.linalg.norm(bias)  # the bias, not noise
    assert m_guided["fixture_work_positive_J"] > 0  # the fixture did lead the probe
    assert m_guided["peak_fixture_force_N"] <= 6.0 + 1e-9  # its cap


def test_cli_experiment_writes_metrics_plots_and_run_logs(tmp_path):
    from falcon_twin.logs import RunLog

    out = tmp_path / "res"
    rc = cli.main(["guidance", "--robot", "optimized", "--mode", "transparent", "--mode",
                   "hold", "--targets", "2", "--out", str(out)])
    assert rc == 0
    report = json.loads((out / "metrics.json").read_text())
    modes = report["robots"]["optimized"]["modes"]
    assert set(modes) == {"transparent", "hold"}
    assert modes["hold"]["error_mean_mm"] < 1.0 < modes["transparent"]["error_mean_mm"]
    assert report["checks"]["optimized"]["transparent_shows_bias"]
    for name in ("paths_optimized.png", "errors.png", "optimized_hold.npz", "index.html",
                 "optimized_hold.csv.gz"):
        assert (out / name).stat().st_size > 0
    log = RunLog.load(out / "optimized_hold.csv")
    assert log.meta["mode"] == "hold" and len(log) > 100
    assert np.isfinite(log.xyz_true).all()
    targets = np.asarray(log.meta["targets_mm"]) * 1e-3
    assert np.allclose(log.reference[0], targets[0])
    with pytest.raises(SystemExit) as exc:  # bad input: refused by the argument's type
        cli.main(["guidance", "--targets", "0"])
    assert exc.value.code == 2


def test_guidance_field_on_the_simulator_moves_toward_target():
    p = FalconParams.preset("optimized")
    with SimBackend(p, encoder="quadrature") as be:
        state = be.home()
        home = state.platform_xyz.copy()
        target = home + np.array([0.01, -0.008, 0.006])
        c = GuidanceController(p, be.control_period, target[None],
                               guidance=GuidanceField(integral=0.0))
        c.reset(state)
        for _ in range(600):
            be.write(c.update(state))
            state = be.step()
    assert np.linalg.norm(state.platform_xyz - target) < 0.1 * np.linalg.norm(home - target)


def test_guidance_on_the_designers_pick_below_1mm():
    """The designer's pick (a design nobody had driven before it was saved) guided to the
    first targets of the 12-core plan about its home: published 0.11 mm mean error over the
    12 targets (docs/guidance.md, ``falcon-twin guidance --robot models/designs/pick.toml``)."""
    p = FalconParams.resolve(str(DESIGN_PICK))
    plan = twelve_core(params=p).subset(3)
    guided = run_one(p, plan, "guidance", seed=5)
    assert guided.completed
    m = guided.metrics()
    assert m["error_mean_mm"] < 0.2  # measured 0.108 mm

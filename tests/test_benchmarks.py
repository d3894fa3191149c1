"""Smoke tests of the benchmarks in ``benchmarks/``: each runs in a subprocess on its smallest
settings and must exit as documented and print its figure lines, so that none can rot.

No timing is asserted. A benchmark with a speed goal (Track-v0 against Reacher-v5, the batched
env against the physics limit, SimBackend against mj_step, the serial link's closed-loop rate)
prints ``FAILED: ...`` and exits 1 when the goal is missed, which a loaded machine may do: that
exit is accepted only with its FAILED line naming the goal. Any other exit status, a traceback
or a missing figure line fails the test. Each run also writes its ``--json`` file (default
``results/bench_<name>.json``): its context (command, date, CPU count, load average at start
and end, goals with their verdicts, matching the exit status) is checked, and the docs block
``scripts/docs_figures.py`` renders from it must name the command and every goal.
``bench_hil`` and ``bench_serial`` run on the AVR emulator (simavr), as the hil tests do. The
four quick ones take 45 s together at load 12 on the shared 2-core machine (mostly each
process's imports and kernel compilation); those over ~15 s there (the plant and simulator
benchmarks, the env benchmarks, the optimiser's kernel check, the two long experiments) are
marked slow.
"""

from __future__ import annotations

import datetime
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from repo_scripts import docs_figures

import falcon_twin

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
_NUMBER = r"[-+]?[\d,]+(?:\.\d+)?(?:e[-+]?\d+)?"


#: the emulated board missed the serial handshake's 500 ms (seen at load 10+ with three
#: emulators side by side): the machine, not the benchmark; such a run is tried once more
_BOARD_TOO_SLOW = "LinkLostError: no ACK of SetMode"


def _run(tmp_path: Path, script: str, *args: str, timeout: float = 300,
         emulator: bool = False) -> tuple[int, str]:
    """Run ``benchmarks/<script> args`` from ``tmp_path`` with this test's falcon_twin on the
    path; returns the exit status and stdout (stderr must hold no traceback). ``emulator``:
    a run whose board missed the handshake (:data:`_BOARD_TOO_SLOW`) is run once more."""
    env = dict(os.environ)
    package_root = str(Path(falcon_twin.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    env.setdefault("MPLBACKEND", "Agg")
    for attempt in range(2 if emulator else 1):
        proc = subprocess.run([sys.executable, str(BENCHMARKS / script), *args], cwd=tmp_path,
                              env=env, capture_output=True, text=True, timeout=timeout)
        if not (emulator and attempt == 0 and _BOARD_TOO_SLOW in proc.stderr):
            break
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return proc.returncode, proc.stdout


def _lines(out: str, *patterns: str) -> None:
    """Every pattern (a regex, ``#`` standing for a number) matches a line of ``out``."""
    for pattern in patterns:
        regex = re.compile(pattern.replace("#", _NUMBER))
        assert any(regex.search(line) for line in out.splitlines()), (pattern, out)


def _speed_goal(rc: int, out: str, failed: str) -> None:
    """Exit 0, or 1 with the FAILED line of a missed speed goal (``failed``: its regex)."""
    assert rc in (0, 1), (rc, out)
    fails = [line for line in out.splitlines() if line.startswith("FAILED")]
    if rc == 0:
        assert not fails, out
    else:
        assert fails and all(re.match(failed.replace("#", _NUMBER), f) for f in fails), out


def _figures(tmp_path: Path, script: str, block: str, rc: int | None = None,
             path: str | None = None) -> dict:
    """The JSON ``script`` wrote (``path``, default ``results/bench_<name>.json`` under
    ``tmp_path``): its context keys checked, its goals' verdicts against the exit status
    ``rc`` (exit 1 exactly when a goal was missed; None: not checked), and the docs block
    ``block`` rendered from it."""
    name = script.removeprefix("bench_").removesuffix(".py")
    m = json.loads((tmp_path / (path or f"results/bench_{name}.json")).read_text())
    assert m["command"].startswith(f"benchmarks/{script}"), m["command"]
    assert m["cpu_count"] == os.cpu_count()
    assert datetime.datetime.fromisoformat(m["date"]).tzinfo is not None
    for key in ("load_average_start", "load_average_end"):
        assert len(m[key]) == 3 and all(v >= 0 for v in m[key]), m[key]
    for g in m["goals"]:
        assert set(g) == {"figure", "value", "goal", "op", "unit", "met"}, g
    if rc is not None:
        assert (rc == 1) == any(not g["met"] for g in m["goals"]), (rc, m["goals"])
    text = docs_figures.TABLES[block][1](m, "results/x.json")
    assert f"`.venv/bin/python {m['command']}`" in text
    assert f"load average {m['load_average_start'][0]:.1f} at its start" in text
    for g in m["goals"]:
        assert g["figure"] in text and ("NOT met" in text) != all(
            x["met"] for x in m["goals"]), (g, text)
    return m


def test_every_benchmark_has_a_docs_block():
    """Each benchmark's default JSON has a block in scripts/docs_figures.py and in the docs."""
    files = {rel for rel, _ in docs_figures.TABLES.values()}
    for script in sorted(p.stem for p in BENCHMARKS.glob("bench_*.py")):
        assert f"{script}.json" in files, script
    for name, (rel, _) in docs_figures.TABLES.items():
        if rel.startswith("bench_"):
            docs_figures.published(name)  # LookupError when no page holds it


def test_every_benchmark_has_a_smoke_test():
    here = Path(__file__).read_text()
    scripts = sorted(p.name for p in BENCHMARKS.glob("bench_*.py"))
    assert scripts, BENCHMARKS
    assert [s for s in scripts if f'"{s}"' not in here] == []


def test_bench_control(tmp_path):
    rc, out = _run(tmp_path, "bench_control.py", "--seconds", "0.1")
    assert rc == 0, out
    _lines(out, r"^control period 1 ms, quadrature encoders, 0\.1 s simulated per figure",
           r"haptic PID \(Fig 18\)\s+physics\s+# +update fast\s+# plain\s+# \(\s*#x\)\s+"
           r"whole loop\s+# =\s+#x real time,\s+#x the physics",
           r"position loop \(Fig 20\)\s+physics\s+# +update\s+# \(no fast path\)\s+whole loop")
    m = _figures(tmp_path, "bench_control.py", "bench-control")
    assert [r["controller"] for r in m["controllers"]] == ["haptic PID (Fig 18)",
                                                           "position loop (Fig 20)"]
    assert len(m["goals"]) == 2


@pytest.mark.slow
def test_bench_plant(tmp_path):
    rc, out = _run(tmp_path, "bench_plant.py", "--steps", "100", "--rounds", "1")
    _speed_goal(rc, out, r"FAILED: SimBackend write \+ step alone costs #x mj_step")
    _lines(out, r"best of 1 rounds of 100 periods",
           *(rf"^  {re.escape(row)}\s+#\s+#\s+#$" for row in (
               "mj_step, Python loop (physics only)", "Plant.step, compiled",
               "Plant.step, reference", "SimBackend write + step, compiled",
               "SimBackend write + step, reference")),
           r"^  Plant\.step, slamming PWM, projecting\s+#\s+#\s+#$",
           r"^  Plant\.step, slamming PWM, plain\s+#\s+#\s+#$",
           r"slamming PWM: the loop projection fired on # % of the periods and the period "
           r"cost #x the period without it",
           r"SimBackend write \+ step: compiled #x faster than the reference")
    m = _figures(tmp_path, "bench_plant.py", "bench-plant", rc)
    assert len(m["cases"]) == 10 and m["rounds"] == 1
    assert 0 <= m["slamming_projected_fraction"] < 1 and m["slamming_projection_cost"] > 0


@pytest.mark.slow
def test_bench_sim(tmp_path):
    rc, out = _run(tmp_path, "bench_sim.py", "--steps", "400", "--repeats", "1",
                   "--json", "sim.json")
    assert rc == 0, out
    _lines(out, r"^physics steps per second, one thread \(original, 400 steps",
           r"^  Falcon, closed loops\s+18\s+\d+\s+1\.00(\s+#){5}$",
           r"^  Falcon tree, no loops\s+18\s+0", r"^  Reacher-v5\s+",
           r"ratios \(per CPU second and physics step\): closed/tree #, closed/Reacher-v5 #",
           r"target >= 100x real time at 1 ms on one core: #x wall, #x per CPU second -> "
           r"(met|NOT met)",
           r"^mujoco\.rollout, closed-loop model, 8 rollouts of 100 steps",
           r"^Python loops: Reacher-v5 env\.step #/s .* SimBackend\.step \(1 ms period\) #/s")
    figures = _figures(tmp_path, "bench_sim.py", "bench-sim", path="sim.json")
    assert [r["model"] for r in figures["rows"]][:2] == ["Falcon, closed loops",
                                                         "Falcon tree, no loops"]


def test_bench_design(tmp_path):
    # the goal is a wall time: set out of reach of any machine, the run must pass
    rc, out = _run(tmp_path, "bench_design.py", "--designs", "40", "--pop", "20",
                   "--goal", "1e9", "--json", "design.json")
    assert rc == 0, out
    _lines(out, r"^numpy models: # designs/s; kernel: # designs/s on 1 thread\(s\)",
           r"kernel / numpy = #x$", r"^NSGA-II, 40 designs: # s wall \(# designs/s\)",
           r"^PASSED: 40 designs in # s")
    figures = _figures(tmp_path, "bench_design.py", "bench-design", rc, path="design.json")
    assert figures["passed"] and figures["nsga2_designs"] == 40


def test_bench_hil(tmp_path):
    rc, out = _run(tmp_path, "bench_hil.py", "--seconds", "0.2", emulator=True)
    assert rc == 0, out
    _lines(out, r"^bare lockstep: # us per 1 ms slice \(MuJoCo # us, pipe \+ emulated MCU # "
                r"us\): real-time factor #$",
           r"^HilBackend, 200 Hz PWM commands over the emulated UART: real-time factor #$")
    m = _figures(tmp_path, "bench_hil.py", "bench-hil", rc)
    assert m["bare"]["realtime_factor"] > 0 and m["goals"] == []


def test_bench_serial(tmp_path):
    rc, out = _run(tmp_path, "bench_serial.py", "--pings", "10", "--seconds", "0.1",
                   emulator=True)
    _speed_goal(rc, out, r"FAILED: closed-loop rate below the goal: ")
    for baud in ("115200", "1000000"):
        _lines(out, rf"^{baud} baud \(emulator at # x real time")
    _lines(out, r"telemetry asked every 1 ms: # frames/s received",
           r"velocity commands sent back to back:\s+#/s accepted",
           r"closed loop .*: # cycles per firmware s .* goal >= #/s (met|NOT MET)$",
           r"round trip PING->PONG over 10: p50 # ms, p90 # ms, p99 # ms, max # ms")
    m = _figures(tmp_path, "bench_serial.py", "bench-serial", rc)
    assert sorted(m["bauds"]) == ["1000000", "115200"] and len(m["goals"]) == 2


@pytest.mark.slow
def test_bench_optimize(tmp_path):
    rc, out = _run(tmp_path, "bench_optimize.py", "--sets", "2", "--no-full", "--json",
                   "optimize.json")
    assert rc == 0, out  # without the full Table 2 run no goal is timed: FAILED is a bug
    _lines(out, r"^faithful kernel \(\d+ threads?\): # evaluations/s",
           r"^numpy reference \(1 thread\): # evaluations/s faithful, # well-posed",
           r"^agreement on \d+ sets: counts equal True, max relative cost difference #$")
    m = _figures(tmp_path, "bench_optimize.py", "bench-optimize", rc, path="optimize.json")
    assert m["failed"] == [] and m["goals"] == []  # no full pass: no goal timed


@pytest.mark.slow
def test_bench_envs(tmp_path):
    rc, out = _run(tmp_path, "bench_envs.py", "--seconds", "0.2", "--rounds", "1")
    _speed_goal(rc, out, r"FAILED: ratio #, below the 1\.0 goal")
    _lines(out, r"^Track-v0 \(original, 5 ms per step\): # env steps/s, real-time factor #",
           r"^Reacher-v5 \(20 ms per step\): # env steps/s",
           r"^ratio Track-v0 / Reacher-v5: # \(median of 1 alternated rounds: #\)",
           r"^Track-v0's physics alone .*: # env steps/s, #x Reacher-v5's whole loop",
           r"^bound of the ratio \(Track-v0's physics plus its action sampling, # us\): # "
           r"env steps/s, #x Reacher-v5's whole loop")
    m = _figures(tmp_path, "bench_envs.py", "bench-envs", rc)
    assert len(m["ratios"]) == 1
    assert m["ratio"] <= m["bound_ratio"] * 1.1  # no step beats its own physics + sampling


@pytest.mark.slow
def test_bench_envs_vector(tmp_path):
    rc, out = _run(tmp_path, "bench_envs.py", "--vector", "4", "--seconds", "0.2")
    _speed_goal(rc, out, r"FAILED: #% of the physics-only limit, below the 70 % goal")
    _lines(out, r"^TrackVecEnv, 4 robots \(original\), .*: # env steps/s",
           r"^physics-only limit: \d+ cores x # physics steps/s / 5 per env step = #",
           r"^fraction of the limit: #% \(goal >= 70 %")
    m = _figures(tmp_path, "bench_envs.py", "bench-envs-vector", rc,
                 path="results/bench_envs_vector.json")
    assert m["n"] == 4


@pytest.mark.slow
def test_bench_experiments(tmp_path):
    """The demo and guidance on short runs (the speed goals are the full runs'; OVER is
    printed, not failed); exit 1 only when a run fails, which is a bug."""
    rc, out = _run(tmp_path, "bench_experiments.py", "--periods", "0.05", "--targets", "1",
                   "--workers", "1")
    assert rc == 0, out
    for name, goal in (("demo", 15), ("guidance", 45)):
        _lines(out, rf"^{name}\s+wall\s+# s \((within|OVER) the {goal} s goal\)\s+CPU\s+# s"
                    r"\s+simulated\s+# s =\s+#x the wall time\s+load # -> # on \d+ cores\s+"
                    r"status ok$")
    m = _figures(tmp_path, "bench_experiments.py", "bench-experiments")
    assert m["goals"] == []  # shortened runs: the goals are the full runs'
    assert not any(r["full_run"] for r in m["experiments"].values())


@pytest.mark.slow
def test_bench_envs_gain_tuning_json(tmp_path):
    """``--gain-tuning`` at its smallest settings (one tuner evaluation, one worker) writes
    its figures where the docs block reads them; its figure functions are smoke-tested in
    tests/test_envs_tuning.py."""
    rc, out = _run(tmp_path, "bench_envs.py", "--gain-tuning", "--evaluations", "1",
                   "--workers", "1", timeout=600)
    assert rc == 0, out  # exit 1 only when the fast loop or the pool changed a result
    _lines(out, r"^GainTuning-v0 evaluations/s \(original; one evaluation = 3 segments",
           r"histories on the pool identical to the serial runs: yes")
    m = _figures(tmp_path, "bench_envs.py", "bench-envs-gain-tuning", rc,
                 path="results/bench_envs_gain_tuning.json")
    assert m["same_cost"] and m["identical"] and m["workers"] == 1

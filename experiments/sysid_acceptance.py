"""The system-identification acceptance run (docs/twin.md, "System identification: the
acceptance run"): a co-simulated excitation (real firmware under simavr, MuJoCo plant) of a
plant perturbed from the ``original`` preset (c_d +40 %, coulomb_friction +30 %, I_m -20 %,
8 ms link delay), identified by ``falcon_twin.twin.sysid`` from the log alone.

    .venv/bin/python experiments/sysid_acceptance.py [--out results/sysid_acceptance]

Writes what ``falcon-twin sysid`` writes (``identified.toml``, ``sysid.json``, ``report.md``,
the replays and their compare reports) with the truth and the measured command-to-plant
pipeline added to ``sysid.json``; ``scripts/docs_figures.py`` makes the docs' table from it.
``tests/test_sysid.py`` runs the same excitation and fit (about 65 s on an idle 2-core machine,
150-205 s at load 8-10). Exits 1 with FAILED when a factor is more than 10 % off its truth.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from falcon_twin import FalconParams
from falcon_twin.jsonio import write_json
from falcon_twin.logs import RunLog
from falcon_twin.twin import sysid
from falcon_twin.twin.excite import run_excitation

NOMINAL = FalconParams.preset("original")
#: the perturbed plant's factors on the nominal, by mujoco.sysid's parameter kind
TRUTH_FACTORS = {"damping": 1.4, "frictionloss": 1.3, "armature": 0.8}
TRUTH = NOMINAL.replace(c_d=1.4 * NOMINAL.c_d, coulomb_friction=1.3 * NOMINAL.coulomb_friction,
                        I_m=0.8 * NOMINAL.I_m)
LINK_DELAY = 0.008  # s
SEED = 1
MAX_ITERS = 12


def pipeline_latency(log: RunLog, history) -> float:
    """Measured command-to-plant delay (s) of the co-simulation: for every command change,
    from the start of the period the log assigns it to (the previous row's time) to the slice
    where the plant first received it (median over the changes)."""
    ht = np.array([h[0] for h in history])
    hd = np.array([h[1] for h in history])
    t, cmd = log.time, log.command
    lat = []
    for k in range(1, len(t)):
        if np.allclose(cmd[k], cmd[k - 1]):
            continue
        want = sysid.firmware_duty(cmd[k])
        later = np.flatnonzero((ht >= t[k - 1]) & np.all(np.isclose(hd, want), axis=1))
        if later.size:
            lat.append(ht[later[0]] - t[k - 1])
    return float(np.median(lat))


def excite(path) -> tuple[RunLog, float]:
    """The co-simulated excitation (16 common-mode episodes) into ``path``; returns the log
    and the measured pipeline latency (s)."""
    from falcon_twin.backends.hil import HilBackend, build_cosim

    build_cosim()
    robot = HilBackend(NOMINAL, plant_params=TRUTH, link_delay=LINK_DELAY, mode="pwm",
                       control_period=0.005)
    robot.cosim.record = True
    with robot:
        run_excitation(robot, path, seed=SEED, backend="hil")
        latency = pipeline_latency(RunLog.load(path), robot.cosim.history)
    return RunLog.load(path), latency


def identify(log: RunLog, latency: float, out) -> tuple[sysid.SysidResult, dict]:
    """Fit, replays before/after and the report into ``out``; returns the result and the
    ``sysid.json`` written (with ``truth`` and ``acceptance``: link delay, pipeline)."""
    out = Path(out)
    result = sysid.identify(log, max_iters=MAX_ITERS)
    summary = sysid.before_after(log, result, out)
    sysid.write_report(result, out, comparison=summary,
                       truth={"factors": TRUTH_FACTORS, "link_delay_ms": LINK_DELAY * 1e3})
    data = json.loads((out / "sysid.json").read_text())
    data["acceptance"] = {"pipeline_latency_ms": latency * 1e3, "seed": SEED,
                          "max_iters": MAX_ITERS, "excitation_log": str(log.path)}
    write_json(out / "sysid.json", data)
    return result, data


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results/sysid_acceptance"))
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    log, latency = excite(args.out / "excitation.csv")
    result, data = identify(log, latency, args.out)
    f = result.factors
    bad = [k for k, v in TRUTH_FACTORS.items() if abs(f[k] / v - 1) > 0.10]
    for k, v in TRUTH_FACTORS.items():
        print(f"{k}: {f[k]:.3f} (truth {v:.2f}, {100 * (f[k] / v - 1):+.1f} %)")
    cmp = data["comparison"]
    print(f"delay {result.delay * 1e3:.2f} ms (link {LINK_DELAY * 1e3:g} ms, pipeline measured "
          f"{latency * 1e3:.2f} ms); replay RMSE {cmp['rmse_before_deg']:.2f} -> "
          f"{cmp['rmse_after_deg']:.2f} deg ({cmp['improvement']:.1f}x); results in {args.out}")
    if bad:
        print(f"FAILED: {', '.join(bad)} more than 10 % off the truth")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Do the generated models stay in their working assembly mode? Stops, base plate, loops.

For the presets and ``--random`` random designs in Table 2's box (``model.build`` accepting
them; the original's c, s, phi and joint ranges): the stops ``model.build`` derived, the base
plate's radius, then ``--drops`` unpowered drops under gravity (the first from home, the others
from random usable poses within the stops) and ``--pwm-runs`` runs of open-loop random PWM
(+-15 % duty redrawn every 50 ms, ``--pwm-s`` long) from home, batched with mujoco.rollout
(``falcon_twin.experiments.working_mode.check_design``). Goals (issue 15, part 3): never the
other assembly mode, the platform within 1e-4 m of ``kinematics.forward``, no stop passed by
more than 1 deg in a drop, loop misfit under 1e-5 m. Prints FAILED and exits 1 when one is
missed.

    .venv/bin/python experiments/working_mode.py [--random 20] [--drops 200] [--pwm-runs 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from falcon_twin.experiments.working_mode import check_design, random_designs
from falcon_twin.model import working_stops
from falcon_twin.model.mjcf import plate_radius
from falcon_twin.params import PRESETS, FalconParams


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=20, help="random designs besides the presets")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--drops", type=int, default=200)
    ap.add_argument("--drop-s", type=float, default=0.6)
    ap.add_argument("--pwm-runs", type=int, default=2)
    ap.add_argument("--pwm-s", type=float, default=5.0)
    ap.add_argument("--json", default=None, metavar="FILE")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    designs = [FalconParams.preset(p) for p in sorted(PRESETS)]
    extra, refused = random_designs(args.random, seed=args.seed)
    designs += extra
    print(f"{len(extra)} random designs accepted by model.build, {len(refused)} refused")
    for p, why in refused:
        print(f"  refused {p.name}: {why}")
    rows = []
    print(f"{'design':12s} {'a b d r pv0 (mm)':22s} {'plate':>5s} {'left':>4s} {'fk drop':>8s} "
          f"{'fk pwm':>8s} {'mis drop':>8s} {'mis pwm':>8s} {'over':>5s} {'home':>5s} "
          f"{'z min':>6s}  stops moved")
    for p in designs:
        r = check_design(p, n_drops=args.drops, drop_s=args.drop_s, n_pwm=args.pwm_runs,
                         pwm_s=args.pwm_s)
        stops = working_stops(p)
        geo = " ".join(f"{getattr(p, k) * 1e3:.0f}" for k in ("a", "b", "d", "r", "pv0"))
        print(f"{p.name:12s} {geo:22s} {plate_radius(stops.params) * 1e3:5.0f} "
              f"{r.left_mode:4d} {r.fk_err_drop:8.1e} {r.fk_err_pwm:8.1e} {r.misfit_drop:8.1e} "
              f"{r.misfit_pwm:8.1e} {r.overshoot_deg:5.2f} {r.overshoot_home_deg:5.2f} "
              f"{r.z_min * 1e3:6.1f}  {'; '.join(stops.changes) or '-'}", flush=True)
        rows.append({**r.as_dict(), "stops_moved": list(stops.changes),
                     "plate_radius": plate_radius(stops.params)})
    print("(fk: |platform - kinematics.forward(theta1)| m; mis: largest loop misfit m; over/home: "
          "deg past a stop in the drops / the drop from home; z min: lowest platform z mm; "
          "plate: base plate radius mm)")
    goals = {
        "never the other assembly mode": all(r["left_mode"] == 0 for r in rows),
        "platform within 1e-4 m of forward": all(
            max(r["fk_err_drop"], r["fk_err_pwm"]) < 1e-4 for r in rows),
        "no stop passed by more than 1 deg in a drop": all(
            r["overshoot_deg"] <= 1.0 for r in rows),
        "loop misfit under 1e-5 m": all(
            max(r["misfit_drop"], r["misfit_pwm"]) < 1e-5 for r in rows),
    }
    worst = {k: float(np.max([r[k] for r in rows])) for k in
             ("fk_err_drop", "fk_err_pwm", "misfit_drop", "misfit_pwm", "overshoot_deg")}
    for goal, met in goals.items():
        print(f"  {goal}: {'met' if met else 'NOT met'}")
    print(f"  worst: {', '.join(f'{k} {v:.3g}' for k, v in worst.items())}; "
          f"{time.perf_counter() - t0:.0f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "goals": goals, "worst": worst}, f, indent=2)
    if not all(goals.values()):
        missed = [g for g, m in goals.items() if not m]
        print(f"FAILED: {'; '.join(missed)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

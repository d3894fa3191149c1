"""Do the generated models stay in their working assembly mode? Stops, base plate, loops.

For the presets, the designs shipped in ``models/designs/`` (the designer's pick and the two
front designs; ``--design FILE`` adds any parameter file, ``--no-shipped`` leaves those out)
and ``--random`` random designs in Table 2's box (``model.build`` accepting them; the
original's c, s, phi and joint ranges): the stops ``model.build`` derived, the base
plate's radius, then ``--drops`` unpowered drops under gravity (the first from home, the others
from random usable poses within the stops) and ``--pwm-runs`` runs of open-loop random PWM
(+-15 % duty redrawn every 50 ms, ``--pwm-s`` long) from home, stepped through the plant's
compiled period with its loop projection (``--no-loop-projection``: without it, as plain
MuJoCo steps; ``falcon_twin.experiments.working_mode.run_experiment``). Goals (issue 15,
part 3): never the other assembly mode, the platform within 1e-4 m of
``kinematics.forward``, no stop passed by more than 1 deg falling from home, loop misfit
under 1e-5 m (the deepest pass of a stop in the other drops is printed too). Prints FAILED and
exits 1 when one is missed.

    .venv/bin/python experiments/working_mode.py [--random 20] [--drops 200] [--pwm-runs 2]
    .venv/bin/python experiments/working_mode.py --design my.toml --random 0
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from falcon_twin.experiments.results import write_json
from falcon_twin.experiments.working_mode import format_goals, run_experiment
from falcon_twin.params import FalconParams
from falcon_twin.plant.fast import LOOP_GATE

#: the designs the designer's run shipped (models/designs/*.toml)
SHIPPED = sorted((Path(__file__).resolve().parents[1] / "models" / "designs").glob("*.toml"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=20, help="random designs besides the presets")
    ap.add_argument("--design", action="append", default=[], metavar="FILE",
                    help="a parameter file (TOML/JSON, mm and deg) to drive too; repeatable")
    ap.add_argument("--no-shipped", action="store_true",
                    help="leave out the designs shipped in models/designs/")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--drops", type=int, default=200)
    ap.add_argument("--drop-s", type=float, default=0.6)
    ap.add_argument("--pwm-runs", type=int, default=2)
    ap.add_argument("--pwm-s", type=float, default=5.0)
    ap.add_argument("--no-loop-projection", action="store_true",
                    help="step without the plant's projection of the loops (plain MuJoCo)")
    ap.add_argument("--json", default=None, metavar="FILE")
    ap.add_argument("--quiet", action="store_true",
                    help="no progress bar (default: a progress bar on stderr)")
    args = ap.parse_args(argv)
    files = ([] if args.no_shipped else SHIPPED) + [Path(f) for f in args.design]
    try:
        designs = tuple(FalconParams.load(f) for f in files)
    except (OSError, ValueError) as exc:
        print(f"FAILED: {exc}", file=sys.stderr)
        return 2
    result = run_experiment(args.random, seed=args.seed, n_drops=args.drops, designs=designs,
                            drop_s=args.drop_s, n_pwm=args.pwm_runs, pwm_s=args.pwm_s,
                            stream=sys.stdout, progress=not args.quiet,
                            loop_gate=None if args.no_loop_projection else LOOP_GATE)
    print(format_goals(result))
    if args.json:
        write_json(args.json, {k: result[k] for k in ("rows", "goals", "worst")})
    return 0 if all(result["goals"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())

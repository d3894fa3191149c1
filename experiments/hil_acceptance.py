"""Issue 12's acceptance figures on the co-simulation (the real firmware ELF under simavr
driving the MuJoCo plant with gravity), quadrature build, original robot:

1. guidance with the simulated operator pushing the plant (its hand is the plant's external
   force): mean targeting error on the first four targets of the 12-core plan (goal < 1 mm);
2. the Fig 19 ellipse under P, PD and PID: e-stops, PID RMSE against the same case on the
   simulator (goal within 2x), the estimate's largest distance to the plant's truth (goal
   0.5 mm);
3. compare of the simulator's and the co-simulation's PID ellipse logs: the pipeline delay it
   reports from the logs against the one measured from the co-simulation's own records (goal
   within 2 ms), also with 8 ms more on the link; and the positions' lag, apart.

Run from the repository root: ``.venv/bin/python experiments/hil_acceptance.py [--periods P]``;
exits 1 when a goal is missed (each figure is printed either way). The runs:
:func:`falcon_twin.experiments.hil_acceptance.run_acceptance`.
"""

import argparse
import sys
from pathlib import Path

from falcon_twin.experiments.hil_acceptance import run_acceptance


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=float, default=1.0, help="ellipse turns (default 1)")
    parser.add_argument("--out", type=Path, default=None, help="folder for the run logs")
    args = parser.parse_args(argv)
    return 0 if run_acceptance(args.periods, args.out, stream=sys.stdout)["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())

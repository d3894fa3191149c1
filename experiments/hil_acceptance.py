"""Issue 12's acceptance figures on the co-simulation (the real firmware under simavr
driving the MuJoCo plant), printed; the runs and the goals are described in
:mod:`falcon_twin.experiments.hil_acceptance`.

Run from the repository root: ``.venv/bin/python experiments/hil_acceptance.py [--periods P]``;
exits 1 when a goal is missed (each figure is printed either way).
"""

import argparse
import sys
from pathlib import Path

from falcon_twin.experiments.hil_acceptance import run_acceptance


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=float, default=1.0, help="ellipse turns (default 1)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder of the run logs and acceptance.json (default "
                             "results/hil_acceptance)")
    args = parser.parse_args(argv)
    return 0 if run_acceptance(args.periods, args.out, stream=sys.stdout)["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())

"""Co-manipulation guidance (issue 9): the biopsy plan under every guidance mode, original and
optimized robot, with a simulated operator.

Run from the repository root: ``.venv/bin/python experiments/guidance.py --help``; the same as
``falcon-twin guidance``. Results go to ``results/guidance/`` (metrics.json, plots, run logs).
"""

import sys

from falcon_twin.guidance.experiment import main

if __name__ == "__main__":
    sys.exit(main())

"""Thesis 6.2 / Fig 19: the ellipse under P, PD and PID force control (original, optimized).

Same as ``falcon-twin ellipse`` (``--help`` lists the options); run from the repository root,
results in ``results/ellipse/`` (metrics.json, the run's data, PNG plots).
"""

import sys

from falcon_twin import cli


def main(argv: list[str] | None = None) -> int:
    return cli.main(["ellipse", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())

"""Co-manipulation guidance (issue 9): the biopsy plan under every guidance mode, original and
optimized robot, with a simulated operator.

Same as ``falcon-twin guidance`` (``--help`` lists the options); run from the repository root,
results in ``results/guidance/`` (metrics.json, plots, run logs). The library:
:mod:`falcon_twin.experiments.guidance`.
"""

import sys

from falcon_twin import cli


def main(argv: list[str] | None = None) -> int:
    return cli.main(["guidance", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())

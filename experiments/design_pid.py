"""Joint-velocity PI design from the linear joint model, checked against the simulator.

Same as ``falcon-twin design-pid`` (``--help`` lists the options); run from the repository root,
results in ``results/design_pid/`` (metrics.json, the run's data, PNG plots).
"""

import sys

from falcon_twin import cli


def main(argv: list[str] | None = None) -> int:
    return cli.main(["design-pid", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())

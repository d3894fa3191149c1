"""The analytic dynamic model (eq 39) against the lumped and the realistic MJCF.

Same as ``falcon-twin validate-dynamics`` (``--help`` lists the options); run from the
repository root,
results in ``results/validate_dynamics/`` (metrics.json, the run's data, PNG plots).
"""

import sys

from falcon_twin import cli


def main(argv: list[str] | None = None) -> int:
    return cli.main(["validate-dynamics", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())

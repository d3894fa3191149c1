"""The designer's optimisation (issue 15, part 2): the same run as ``falcon-twin design``.

NSGA-II front of coverage, force in every direction and size on the SYNTHETIC cloud, the
knee-point pick saved as ``results/design/pick.toml`` (a FalconParams file; its ``mount_z`` is
the design's z), maps, Fig 12, robustness and the goal's verdict. Arguments are the CLI's.

    .venv/bin/python experiments/design.py [--designs 20000] [--out results/design]
"""

from __future__ import annotations

import sys

from falcon_twin.cli import main as cli_main


def main(argv: list[str] | None = None) -> int:
    return cli_main(["design", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())

"""The ``falcon-twin`` command line: a thin front end over library calls.

Each area of the project owns one module in this package with a
``register(subparsers)`` function that adds its sub-commands; the modules are
listed in ``COMMAND_MODULES`` and imported lazily, so a broken or slow area
never stops the others from starting.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from falcon_twin import __version__

# Order is the order of ``falcon-twin --help``.
COMMAND_MODULES = [
    "falcon_twin.cli.geometry",  # ik, fk, params, workspace, demo
    "falcon_twin.cli.model",  # model write, model show
    "falcon_twin.cli.control",  # ellipse, validate-dynamics, design-pid, force-check
    "falcon_twin.cli.twin",  # replay, compare, sysid, hil
    "falcon_twin.cli.envs",  # tune
    "falcon_twin.cli.optimize",  # cloud, optimize
    "falcon_twin.cli.design",  # design (multi-objective designer)
    "falcon_twin.cli.hardware",  # hardware check
    "falcon_twin.cli.guidance",  # guidance, guidance-plan
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="falcon-twin",
        description="Simulation and digital twin of the re-optimized Novint Falcon biopsy robot.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, ConnectionError, RuntimeError, FileNotFoundError) as exc:
        print(f"falcon-twin {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())

"""The ``falcon-twin`` command line: a thin front end over library calls.

Each area of the project owns one module in this package with a
``register(subparsers)`` function that adds its sub-commands; the modules are
listed in ``COMMAND_MODULES`` and imported lazily, so a broken or slow area
never stops the others from starting. The options every command shares (``--robot``,
``--out``, ``--quiet``, times and their units, ``--encoder``, ``--scheduler``) and the
argument types that refuse NaN and negative values are defined once, in
:mod:`falcon_twin.cli.common`.

Imports inside the command functions (``from falcon_twin.experiments import ellipse`` in
``_ellipse`` and the like) are deliberate: building the parser for ``falcon-twin --help`` or
a bad argument should not load what only a run needs (the experiments, matplotlib, meshcat,
dask). It still loads MuJoCo and numba today (0.8-1.2 s on the development machine): the
modules of ``model`` (MuJoCo), ``hardware`` (the serial backend, through
:mod:`falcon_twin.backends`) and ``guidance`` (its choices from :mod:`falcon_twin.guidance.run`,
whose package imports the compiled controller) import them at their top.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from falcon_twin import __version__
from falcon_twin.cli.common import Parser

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
    parser = Parser(
        prog="falcon-twin",
        description="Simulation and digital twin of the re-optimized Novint Falcon biopsy robot.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    for leaf in _leaves(parser):  # an unknown option is reported by the command it follows
        leaf.set_defaults(_parser=leaf)
    return parser


def _leaves(parser: argparse.ArgumentParser) -> list[argparse.ArgumentParser]:
    """The parsers of the commands that run (``ik``, ``model show``, ...)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        return [parser]
    return [leaf for sub in subs[0].choices.values() for leaf in _leaves(sub)]


def main(argv: list[str] | None = None) -> int:
    """Run ``falcon-twin ARGV``; returns the exit code (0 ok, 1 a run that FAILED, 2 bad
    input: one line on stderr). A bad argument exits as argparse does (``SystemExit(2)``,
    one line on stderr), before anything runs. Warnings (a run log cut short) are one line too."""
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    prog = f"falcon-twin {args.command}"

    shown = warnings.showwarning

    def one_line(message, category, *rest, **kw) -> None:
        if issubclass(category, DeprecationWarning | PendingDeprecationWarning):
            shown(message, category, *rest, **kw)  # a library's, for its developers
        else:
            print(f"{prog}: warning: {message}", file=sys.stderr)

    with warnings.catch_warnings():
        warnings.showwarning = one_line
        try:
            return int(args.func(args) or 0)
        except (ValueError, ConnectionError, RuntimeError, OSError) as exc:
            print(f"{prog}: error: {exc}", file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())

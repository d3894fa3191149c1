"""Command-line pieces shared by the areas' CLI modules."""

from __future__ import annotations

import argparse
import math

from falcon_twin.params import PRESETS, FalconParams

__all__ = ["add_params_argument", "finite_float", "params_from_args"]


def add_params_argument(parser: argparse.ArgumentParser, default: str = "original") -> None:
    """``--preset NAME`` or ``--params FILE`` (shared by every command that needs a robot)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--preset", default=None, choices=sorted(PRESETS),
                       help=f"robot preset (default: {default})")
    group.add_argument("--params", default=None, metavar="FILE",
                       help="robot parameter file (TOML, mm and degrees)")
    parser.set_defaults(_default_preset=default)


def params_from_args(args: argparse.Namespace) -> FalconParams:
    if getattr(args, "params", None):
        return FalconParams.load(args.params)
    return FalconParams.preset(args.preset or args._default_preset)


def finite_float(text: str) -> float:
    """argparse ``type``: a finite number (``nan`` and ``inf`` refused, exit 2)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value

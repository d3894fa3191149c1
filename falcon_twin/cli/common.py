"""The command line's one grammar: the options and argument types every area's CLI module
shares.

* **Robots**: ``--robot PRESET_OR_FILE`` (a preset of :data:`falcon_twin.params.PRESETS` or a
  parameter file, TOML or JSON in mm and degrees, resolved by
  :meth:`falcon_twin.params.FalconParams.resolve`), repeatable where a command runs several.
* **Output**: ``--out DIR``, the folder a command writes its results into.
* **Times**: an option without a unit suffix is in seconds (``--duration``, ``--pedal-period``);
  one in milliseconds says so (``--control-period-ms``, ``--link-delay-ms``,
  ``--max-delay-ms``). Lengths on the command line are millimetres, angles degrees.
* **Encoders**: ``--encoder quadrature|single|robot`` (``robot``: as the robot's preset or file
  says); a command lists the values it runs.
* **Dask**: ``--scheduler tcp://HOST:PORT`` runs a command's evaluations on that cluster.
* **Progress**: long jobs show a tqdm bar on stderr by default; ``--quiet`` hides it.
* **Bad arguments** (an unknown robot, NaN, a negative count, a missing argument) exit 2 with
  one line on stderr, ``falcon-twin COMMAND: error: ...``.
"""

from __future__ import annotations

import argparse
import math
import sys

from falcon_twin.params import PRESETS, FalconParams

__all__ = ["Parser", "ENCODERS", "add_robot_argument", "add_out_argument",
           "add_quiet_argument", "add_scheduler_argument", "add_encoder_argument", "robot",
           "robots", "finite_float", "positive_float", "nonnegative_float", "positive_int",
           "nonnegative_int", "ms", "progress_stream"]

#: the values of ``--encoder`` (each command accepts those it runs)
ENCODERS = ("quadrature", "single", "robot")


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit 2): the command, the
    problem, and where to look; no usage block."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


# -- argument types (argparse ``type=``: a bad value exits 2 naming the option) ---------------
def finite_float(text: str) -> float:
    """A finite number (``nan`` and ``inf`` refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must not be negative, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive whole number, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """A whole number >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must not be negative, got {text!r}")
    return value


def robot(text: str) -> FalconParams:
    """A preset name or a parameter file (TOML or JSON, mm and degrees), through the one
    resolver, :meth:`FalconParams.resolve`; a bad name or file exits 2 with its reason."""
    try:
        return FalconParams.resolve(text)
    except (ValueError, OSError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def ms(value: float | None) -> float | None:
    """Milliseconds from the command line to seconds (``*-ms`` options)."""
    return None if value is None else value / 1000.0


# -- options -----------------------------------------------------------------------------------
def add_cloud_argument(p: argparse.ArgumentParser) -> None:
    """``--cloud FILE`` and ``--strict-cloud`` (read back by :func:`cloud_from_args`)."""
    p.add_argument("--cloud", default=None, metavar="FILE",
                   help="tracker export (.csv or .npz, positions in mm); default: the SYNTHETIC "
                        "cloud (falcon_twin.data.synthetic, 22 patients, 10,954 poses)")
    p.add_argument("--strict-cloud", action="store_true",
                   help="refuse a cloud with duplicated or decreasing times within a patient "
                        "(default: load it and list those rows in a warning)")


def cloud_from_args(args):
    """The pose cloud of ``--cloud`` (the SYNTHETIC one when absent), loaded strictly with
    ``--strict-cloud``."""
    from falcon_twin.data import load_cloud, synthetic_cloud

    return (synthetic_cloud() if args.cloud is None
            else load_cloud(args.cloud, strict=args.strict_cloud))


def add_robot_argument(parser: argparse.ArgumentParser, default: str | None = "original", *,
                       repeatable: bool = False, flag: str = "--robot", shown: str | None = None,
                       role: str = "robot") -> None:
    """``--robot PRESET_OR_FILE`` (``type=robot``: the parsed value is a FalconParams, or
    ``default`` resolved). ``repeatable``: a list, None when not given (the command's own
    default). ``shown``: the default as the help names it (default ``default``); ``role``:
    what the robot is for, as the help opens (default "robot")."""
    presets = ", ".join(sorted(PRESETS))
    text = (f"{role}: a preset ({presets}) or a parameter file (TOML or JSON, mm and degrees)"
            + ("; repeat for several" if repeatable else ""))
    if shown or default:
        text += f" (default {shown or default})"
    if repeatable:
        parser.add_argument(flag, action="append", type=robot, default=None,
                            metavar="PRESET_OR_FILE", help=text)
    else:
        parser.add_argument(flag, type=robot, default=default, metavar="PRESET_OR_FILE",
                            help=text)


def robots(values, default=("original", "optimized")) -> list[FalconParams]:
    """The robots of a repeatable ``--robot``, or those of ``default`` when none was given."""
    return list(values) if values else [FalconParams.resolve(d) for d in default]


def add_out_argument(parser: argparse.ArgumentParser, default: str | None,
                     what: str = "results folder") -> None:
    """``--out DIR``: the folder the command writes into."""
    parser.add_argument("--out", default=default, metavar="DIR",
                        help=f"{what} (default {default or 'see above'})")


def add_quiet_argument(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar (shown on stderr by default)."""
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bar (default: a progress bar on stderr)")


def add_scheduler_argument(parser: argparse.ArgumentParser, what: str = "the evaluations") -> None:
    """``--scheduler tcp://HOST:PORT``: a Dask cluster to run on."""
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help=f"Dask scheduler: run {what} on that cluster (workers need "
                             "falcon_twin installed: pip install 'falcon_twin[distributed]')")


def add_encoder_argument(parser: argparse.ArgumentParser, choices=ENCODERS,
                         default: str = "quadrature", note: str = "") -> None:
    """``--encoder``: ``quadrature`` (direction from the second channel), ``single`` (the thesis
    prototype's single channel, direction latched from the command) or ``robot`` (as the
    robot's preset or file says); a command offers the values it runs."""
    parser.add_argument("--encoder", default=default, choices=choices,
                        help=f"encoders: {', '.join(choices)} (default {default}; 'robot': as "
                             f"the robot's preset or file says){'; ' + note if note else ''}")


def progress_stream(args: argparse.Namespace):
    """stderr, or None with ``--quiet`` (for functions taking a progress stream)."""
    return None if getattr(args, "quiet", False) else sys.stderr

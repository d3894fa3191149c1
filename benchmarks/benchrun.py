"""What every benchmark's ``--json FILE`` holds besides its figures: the context they need to be
read (``scripts/docs_figures.py`` renders the docs' benchmark blocks from these files).

A benchmark makes a :class:`BenchRun` when it starts (the command, the date, ``os.cpu_count()``
and the load average then) and calls :meth:`BenchRun.write` at its end (the load average then,
its goals, its figures), through :func:`falcon_twin.experiments.results.write_json` (strict
JSON). Keys of the context:

- ``command``: the command line, ``benchmarks/<script> ARGS``;
- ``date``: start, UTC, ISO 8601 to the second;
- ``cpu_count``: ``os.cpu_count()``;
- ``load_average_start``, ``load_average_end``: ``os.getloadavg()`` (1, 5, 15 min) at the
  start and the end of the run;
- ``goals``: one entry per goal-carrying figure, ``{"figure", "value", "goal", "op", "unit",
  "met"}`` (``op`` ``">="`` or ``"<="``; ``met`` as the benchmark judged it).
"""

from __future__ import annotations

import datetime
import os
import shlex
import sys
from pathlib import Path

from falcon_twin.experiments.results import write_json


def add_json_argument(parser, name: str) -> None:
    """``--json FILE`` (default ``results/bench_<name>.json``)."""
    parser.add_argument("--json", default=f"results/bench_{name}.json", metavar="FILE",
                        help=f"write the figures and their context here (default "
                             f"results/bench_{name}.json)")


def goal(figure: str, value: float, op: str, target: float, unit: str = "",
         met: bool | None = None) -> dict:
    """One goal entry; ``met`` defaults to ``value op target``."""
    if op not in (">=", "<="):
        raise ValueError(f"op must be '>=' or '<=', got {op!r}")
    if met is None:
        met = value >= target if op == ">=" else value <= target
    return {"figure": figure, "value": value, "goal": target, "op": op, "unit": unit,
            "met": bool(met)}


class BenchRun:
    """The context of one benchmark run, taken at its start (``argv``: the arguments the
    script was given; None: ``sys.argv[1:]``)."""

    def __init__(self, script: str, argv: list[str] | None = None):
        args = sys.argv[1:] if argv is None else list(argv)
        self.context = {
            "command": shlex.join([f"benchmarks/{Path(script).name}", *args]),
            "date": datetime.datetime.now(datetime.UTC).replace(microsecond=0).isoformat(),
            "cpu_count": os.cpu_count(),
            "load_average_start": list(os.getloadavg()),
        }

    def write(self, path: str | Path, figures: dict, goals: list[dict] | None = None, *,
              say: bool = True) -> Path:
        """The context, the load average now, ``goals`` and ``figures`` to ``path`` (its
        folder made); prints ``wrote PATH`` unless ``say`` is false (the caller says it)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = {**self.context, "load_average_end": list(os.getloadavg()),
                "goals": goals or [], **figures}
        write_json(path, data)
        if say:
            print(f"wrote {path}")
        return path

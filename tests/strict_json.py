"""A strict JSON reader for the tests: ``NaN``, ``Infinity`` and ``-Infinity`` raise (as in
every parser but Python's), so a results file that loads here loads anywhere."""

from __future__ import annotations

import json
from pathlib import Path


def _refuse(token: str):
    raise ValueError(f"non-standard JSON constant {token}")


def load(path: str | Path):
    """The JSON in ``path``, refusing the non-standard constants."""
    return json.loads(Path(path).read_text(), parse_constant=_refuse)

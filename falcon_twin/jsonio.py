"""Strict JSON for every results file the package writes: one writer, :func:`write_json`.

Strict means what :func:`json.loads` and every other parser accept: no ``NaN`` or
``Infinity`` tokens. :func:`to_jsonable` turns numpy scalars and arrays into plain Python and
non-finite floats into ``None`` (``null``). This module imports numpy only, so every layer
(``twin``, ``optimize``, ``experiments``) may use it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["to_jsonable", "dumps", "write_json"]


def to_jsonable(value):
    """Numpy scalars and arrays to plain Python; non-finite floats to None (valid JSON)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def dumps(data, *, indent: int | None = 2) -> str:
    """``data`` as strict JSON text (:func:`to_jsonable`; anything non-finite left, or a value
    JSON has no type for, raises ``ValueError`` / ``TypeError``)."""
    return json.dumps(to_jsonable(data), indent=indent, allow_nan=False)


def write_json(path: str | Path, data: dict) -> Path:
    """``data`` as strict JSON (:func:`dumps`: numpy to plain Python, non-finite floats to
    null), indented, with a final newline; returns the path. Every results file is written
    here: the experiments' ``metrics.json``, the designer's front, pick and summary,
    ``sysid.json``, ``compare.json`` and the optimiser's report."""
    path = Path(path)
    path.write_text(dumps(data) + "\n")
    return path

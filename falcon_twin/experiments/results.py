"""Results folders: one per experiment run, with a metrics JSON, data files and plots."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["DEFAULT_ROOT", "results_dir", "write_json", "to_jsonable"]

DEFAULT_ROOT = Path("results")


def results_dir(out: str | Path | None, name: str) -> Path:
    """``out`` if given, else ``results/<name>``; created if missing."""
    path = Path(out) if out is not None else DEFAULT_ROOT / name
    path.mkdir(parents=True, exist_ok=True)
    return path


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


def write_json(path: str | Path, data: dict) -> Path:
    path = Path(path)
    path.write_text(json.dumps(to_jsonable(data), indent=2, sort_keys=False) + "\n")
    return path

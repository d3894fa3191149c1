"""The repository's scripts as modules for the tests (they are files, not package modules):
``scripts/docs_figures.py`` (the docs' generated tables) and the experiment scripts."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def load(relpath: str):
    """The module of ``ROOT / relpath``, executed once per call."""
    path = ROOT / relpath
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


docs_figures = load("scripts/docs_figures.py")

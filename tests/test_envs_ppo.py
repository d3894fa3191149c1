"""Smoke test of experiments/train_ppo.py (optional extra ``rl``: stable-baselines3)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3",
                    reason="stable-baselines3 is not installed (optional extra: pip install "
                           "-e '.[rl]')")
pytest.importorskip("falcon_twin.backends.sim", reason="the simulator backend is not built yet")


def _script():
    path = Path(__file__).resolve().parents[1] / "experiments" / "train_ppo.py"
    spec = importlib.util.spec_from_file_location("train_ppo", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["train_ppo"] = mod
    spec.loader.exec_module(mod)
    return mod


def test_short_ppo_run_prints_learned_and_zero_action_returns(capsys):
    rc = _script().main(["--timesteps", "1024", "--episodes", "2", "--duration", "0.2"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "learned policy return" in out and "zero-action return" in out

"""Smoke test of experiments/train_ppo.py (optional extra ``rl``: stable-baselines3).

The script runs in its own interpreter, as a user runs it: importing PyTorch (and its Triton)
into a test process that has already loaded other native libraries can crash the process."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3",
                    reason="stable-baselines3 is not installed (optional extra: pip install "
                           "-e '.[rl]')")

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "train_ppo.py"


def test_short_ppo_run_prints_learned_and_zero_action_returns():
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--timesteps", "1024", "--episodes", "2",
         "--duration", "0.2"],
        capture_output=True, text=True, timeout=600,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "learned policy return" in r.stdout and "zero-action return" in r.stdout

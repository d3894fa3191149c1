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


@pytest.mark.slow
@pytest.mark.timeout(1500)
def test_ppo_learns_to_beat_the_zero_action_policy():
    """The published run (docs/benchmarks.md: 20000 steps, 1 s episodes, seed 0): learned
    return -352 +- 126 against -891 +- 2 for the zero-action policy on five unseen episodes.
    Asserted: the learned policy beats the zero-action one by at least half the published
    margin (539), on the same seeded run. Not run on the development machine of this test
    (stable-baselines3 is an optional extra it does not have): the bound is the published
    figure's, not a measurement of this test."""
    r = subprocess.run(
        [sys.executable, str(SCRIPT), "--timesteps", "20000", "--episodes", "5",
         "--duration", "1.0", "--seed", "0"],
        capture_output=True, text=True, timeout=1200,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    returns = {}
    for line in r.stdout.splitlines():
        name, _, rest = line.strip().partition(":")
        if name in ("learned policy return", "zero-action return", "learned - zero"):
            returns[name] = float(rest.split()[0])
    assert len(returns) == 3, r.stdout
    assert returns["learned - zero"] >= 270.0, r.stdout
    assert returns["learned policy return"] > returns["zero-action return"], r.stdout

"""Numerical guards: a NaN or inf stops the run with one line, exit 3, and the last good checkpoint kept."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch
from conftest import TINY_ENVPOOL, compose_cfg

import safedrive.agents.ppo
import safedrive.training.trainer
from safedrive.common.errors import NonFiniteError
from safedrive.config.checkpoint import load_checkpoint

TINY = [*TINY_ENVPOOL, "ppo.total_frames=256"]  # four batches


@pytest.mark.slow
def test_an_exploding_learning_rate_stops_the_run_with_exit_3(tmp_path):
    run = tmp_path / "run"
    command = [sys.executable, "-m", "safedrive.train", *TINY, "ppo.lr=1e30", "logger=csv", f"hydra.run.dir={run}"]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env={**os.environ}, timeout=300)
    assert result.returncode == 3
    [line] = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert "not finite" in line and "at 64 frames; stopped" in line and "no checkpoint was written" in line
    assert not (run / "checkpoint.pt").exists()


def test_a_nan_after_two_batches_keeps_the_checkpoint_of_the_second(tmp_path, monkeypatch):
    """The blow-up is injected (a NaN written into the critic before the third update): the guard is what is tested."""
    real_update = safedrive.agents.ppo.ppo_update
    calls = []

    def poisoned(data, loss_module, *args, **kwargs):
        calls.append(1)
        if len(calls) == 3:
            with torch.no_grad():
                next(loss_module.critic_network.parameters()).view(-1)[0] = float("nan")
        return real_update(data, loss_module, *args, **kwargs)

    monkeypatch.setattr(safedrive.agents.ppo, "ppo_update", poisoned)
    run = tmp_path / "run"
    with pytest.raises(NonFiniteError) as info:
        safedrive.training.trainer.train(compose_cfg(*TINY, "logger=csv"), run)
    message = str(info.value)
    assert (
        "\n" not in message
        and "at 192 frames" in message
        and "the last good checkpoint (128 frames) is kept" in message
    )
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["frames"] == 128 and not state["complete"]
    assert all(torch.isfinite(t).all() for t in state["critic"].values())
    frames_csv = (run / "csv" / "scalars" / "frames.csv").read_text().split()
    assert [row.split(",")[0] for row in frames_csv] == ["64", "128"]

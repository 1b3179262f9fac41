"""The learning-rate schedule: its rates by hand, the rates a tiny run trains at, a resume that continues the
schedule, and one-line errors for bad values."""

from __future__ import annotations

import math
import shutil

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg, run_scalars
from omegaconf import OmegaConf

import safedrive.training.trainer
from safedrive.agents.schedule import LearningRate
from safedrive.config.checkpoint import load_checkpoint

# 256 frames in batches of 64: the rate of each batch is set from the frames before it (0, 64, 128, 192)
LINEAR = [*TINY_ENVPOOL, "ppo.total_frames=256", "ppo.lr=1e-3", "ppo.lr_schedule=linear", "logger=csv"]


def test_the_rates_by_hand():
    cosine = LearningRate(start=2e-3, final=0.0, schedule="cosine", total=1000)
    assert cosine(0) == 2e-3 and cosine(1000) == pytest.approx(0.0, abs=1e-12)
    assert cosine(250) == pytest.approx(1e-3 * (1 + math.cos(math.pi / 4)))
    linear = LearningRate(start=1e-3, final=2e-4, schedule="linear", total=1000)
    assert [linear(frames) for frames in (0, 500, 1000, 2000)] == pytest.approx([1e-3, 6e-4, 2e-4, 2e-4])
    optimizer = torch.optim.Adam([torch.zeros(1, requires_grad=True)], lr=1.0)
    optimizer.add_param_group({"params": [torch.zeros(1, requires_grad=True)]})
    linear.apply(optimizer, 500)
    assert [group["lr"] for group in optimizer.param_groups] == pytest.approx([6e-4, 6e-4])


def test_a_tiny_run_trains_at_the_scheduled_rates(tmp_path):
    safedrive.training.trainer.train(compose_cfg(*LINEAR), tmp_path)
    rates = run_scalars(tmp_path, "optim/lr")
    assert rates == pytest.approx({64: 1e-3, 128: 7.5e-4, 192: 5e-4, 256: 2.5e-4})
    state = load_checkpoint(tmp_path / "checkpoint.pt")
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(2.5e-4)


def test_the_default_rate_is_constant(tmp_path):
    safedrive.training.trainer.train(compose_cfg(*TINY_ENVPOOL, "logger=csv"), tmp_path)
    assert set(run_scalars(tmp_path, "optim/lr").values()) == {3e-4}


def test_a_resume_continues_the_schedule(tmp_path):
    whole = tmp_path / "whole"
    safedrive.training.trainer.train(compose_cfg(*LINEAR), whole)
    run = shutil.copytree(whole, tmp_path / "run")
    state = load_checkpoint(run / "checkpoint.pt")
    state |= {"frames": 128, "complete": False, "history": [row for row in state["history"] if row[0] <= 128]}
    torch.save(state, run / "checkpoint.pt")
    safedrive.training.trainer.train(OmegaConf.load(run / "config.yaml"), run)
    assert run_scalars(run, "optim/lr") == pytest.approx(run_scalars(whole, "optim/lr"))


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["ppo.lr_schedule=step"], "ppo.lr_schedule='step' is not allowed; ppo.lr_schedule must be one of"),
        (["ppo.lr_final=-1"], "ppo.lr_final=-1.0 is not allowed"),
        (["ppo.lr_schedule=cosine", "ppo.lr_final=0.01"], "ppo.lr_final=0.01 is not allowed; ppo.lr_final must be at"),
    ],
)
def test_bad_schedule_values_are_one_line(overrides, message):
    assert_one_line_error(overrides, message)

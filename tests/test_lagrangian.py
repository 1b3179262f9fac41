"""PPO-Lagrangian: a real tiny run writes lambda to the CSV, lambda follows its rule, and resume restores it."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch
from conftest import TINY_ENVPOOL, compose_cfg
from omegaconf import OmegaConf

import safedrive.training.trainer
from safedrive.config.cli import check_command_line
from safedrive.config.errors import ConfigError
from safedrive.training.checkpoint import load_checkpoint

TINY = [*TINY_ENVPOOL, "variant=lagrangian", "ppo.total_frames=256", "logger=csv"]


def scalars(run: Path, name: str) -> list[tuple[int, float]]:
    with (run / "csv" / "scalars" / f"{name}.csv").open() as handle:
        return [(int(step), float(value)) for step, value in csv.reader(handle)]


@pytest.fixture(scope="module")
def lagrangian_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("lagrangian") / "run"
    safedrive.training.trainer.train(compose_cfg(*TINY), run)
    return run


def test_a_tiny_run_logs_lambda_episode_cost_and_the_cost_critic_loss(lagrangian_run):
    lam, cost = (
        dict(scalars(lagrangian_run, "lagrangian/lambda")),
        dict(scalars(lagrangian_run, "lagrangian/episode_cost")),
    )
    used = dict(scalars(lagrangian_run, "lagrangian/lambda_used"))
    assert sorted(lam) == [64, 128, 192, 256] and scalars(lagrangian_run, "loss/cost_critic")
    # gradient rule, lr 0.5, init 1, limit 0.1: each step adds 0.5 * (J_c - 0.1) to the lambda the update used
    assert used[64] == 1.0
    for step in lam:
        expected = used[step] + 0.5 * (cost[step] - 0.1) if step in cost else used[step]
        assert lam[step] == pytest.approx(min(max(expected, 0.0), 100.0))
    for earlier, later in zip(sorted(lam), sorted(lam)[1:], strict=False):
        assert used[later] == pytest.approx(lam[earlier])  # the next batch trains with the updated lambda


def test_the_checkpoint_holds_the_cost_critic_and_the_multiplier_state(lagrangian_run):
    state = load_checkpoint(lagrangian_run / "checkpoint.pt")
    assert "cost_critic" in state and state["lagrange"]["rule"] == "gradient"
    assert state["lagrange"]["value"] == pytest.approx(scalars(lagrangian_run, "lagrangian/lambda")[-1][1])


def test_resume_restores_lambda(lagrangian_run, tmp_path):
    """A checkpoint at 128 frames of the run above, resumed: its first update trains with the saved lambda."""
    run = shutil.copytree(lagrangian_run, tmp_path / "run")
    state = load_checkpoint(run / "checkpoint.pt")
    at_128 = dict(scalars(run, "lagrangian/lambda"))[128]
    state["lagrange"]["value"] = at_128
    state |= {"frames": 128, "complete": False, "history": [row for row in state["history"] if row[0] <= 128]}
    torch.save(state, run / "checkpoint.pt")
    safedrive.training.trainer.train(OmegaConf.load(run / "config.yaml"), run)
    used = dict(scalars(run, "lagrangian/lambda_used"))
    assert used[192] == pytest.approx(at_128)


@pytest.mark.parametrize(
    "override, message",
    [
        ("variant.agent.cost_limit=-0.1", "variant.agent.cost_limit=-0.1 is not allowed"),
        ("variant.agent.multiplier.lr=0", "variant.agent.multiplier.lr=0 is not allowed; "),
        ("variant.agent.multiplier.max=0.5", "variant.agent.multiplier.max=0.5 is not allowed; "),
        ("variant.agent.multiplier.rule=adam", "variant.agent.multiplier.rule='adam' is not allowed; "),
        ("variant.agent.cost_gamma=1.5", "variant.agent.cost_gamma=1.5 is not allowed"),
        ("+variant.agent.beta=1", "variant.agent.beta is not a known key; allowed: cost_limit"),
    ],
)
def test_bad_lagrangian_values_are_one_line(override, message):
    with pytest.raises(ConfigError) as info:
        check_command_line(["variant=lagrangian", override])
    assert str(info.value).startswith(message) and "\n" not in str(info.value)

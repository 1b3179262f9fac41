"""PPO-Lagrangian: a real tiny run writes lambda to the CSV, lambda follows its rule, resume restores it, and the
mixed advantage, the cost critic and the loss that takes them match a batch computed by hand."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
import torch
from conftest import TINY_ENVPOOL, compose_cfg
from omegaconf import OmegaConf
from tensordict import TensorDict

import safedrive.training.trainer
from safedrive.agents.lagrangian import LagrangianAgent
from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.cli import check_command_line
from safedrive.config.schema import check_config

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


def hand_batch(agent: LagrangianAgent) -> TensorDict:
    """One episode of 3 steps, observation 1-d, ended at its last step: rewards 1, 2, 4 and costs 0, 1, 0."""

    obs = torch.tensor([[[0.0], [1.0], [2.0]]])
    next_obs = torch.tensor([[[1.0], [2.0], [3.0]]])
    done = torch.tensor([[[False], [False], [True]]])
    batch = TensorDict(
        {
            "observation": obs,
            "action": torch.zeros(1, 3, dtype=torch.long),
            "next": {
                "observation": next_obs,
                "reward": torch.tensor([[[1.0], [2.0], [4.0]]]),
                "cost": torch.tensor([[[0.0], [1.0], [0.0]]]),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
            },
        },
        batch_size=[1, 3],
    )
    with torch.no_grad():
        batch["action_log_prob"] = agent.actor.get_dist(batch.select("observation")).log_prob(batch["action"])
    return batch


def constant_critic(critic: torch.nn.Module, value: float) -> None:
    """Makes ``critic`` output ``value`` on every observation: its last layer's weights 0, its bias ``value``."""
    last = [m for m in critic.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(value)


@pytest.mark.parametrize(
    "lam, expected",
    [
        # A_r = [3, 4, 4] (gamma 0.5, lambda 1, V_r = 0): mean 11/3, std 1/sqrt(3): norm = [-2, 1, 1] / sqrt(3).
        (0.0, [-2 / 3**0.5, 1 / 3**0.5, 1 / 3**0.5]),
        # A_c = G_c - V_c = [0.5, 1, 0] - 0.5 = [0, 0.5, -0.5] (mean 0): (norm - 3 A_c) / 4.
        (3.0, [(-2 / 3**0.5) / 4, (1 / 3**0.5 - 1.5) / 4, (1 / 3**0.5 + 1.5) / 4]),
    ],
)
def test_the_mixed_advantage_and_the_cost_critic_by_hand(lam, expected):
    run = check_config(compose_cfg("variant=lagrangian", "ppo.gamma=0.5", "ppo.gae_lambda=1.0"))
    agent = LagrangianAgent(cost_limit=0.1, cost_gamma=0.5, cost_lambda=1.0, multiplier={"init": lam, "max": 10.0})
    agent.build(1, 5, run.ppo, run.model, torch.device("cpu"))
    constant_critic(agent.critic, 0.0)
    constant_critic(agent.cost_critic, 0.5)
    data = agent.mixed_advantage(hand_batch(agent))
    torch.testing.assert_close(data["cost_advantage"].reshape(-1), torch.tensor([0.0, 0.5, -0.5]))
    torch.testing.assert_close(data["cost_value_target"].reshape(-1), torch.tensor([0.5, 1.0, 0.0]))
    torch.testing.assert_close(data["advantage"].reshape(-1), torch.tensor(expected))
    flat = data.reshape(-1)
    # The cost critic's loss: critic_coeff (0.5) x mean((0.5 - [0.5, 1, 0])^2) = 0.5 x 1/6.
    loss = agent.cost_critic_loss(flat)["loss_cost_critic"]
    torch.testing.assert_close(loss, torch.tensor(0.5 / 6))
    # ClipPPOLoss takes the mixed advantage as it is (its own normalisation is off): -mean(ratio x A), at ratios
    # inside the clip range (log-ratios 0.1, -0.1, 0.05).
    log_ratio = torch.tensor([0.1, -0.1, 0.05])
    flat["action_log_prob"] = flat["action_log_prob"] - log_ratio
    objective = agent.loss_module(flat.exclude("next"))["loss_objective"]
    torch.testing.assert_close(objective, -(log_ratio.exp() * torch.tensor(expected)).mean())

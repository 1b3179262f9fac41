"""The paper's constraints on the teacher-guided agent: kickstart_soft and kickstart_hard join a constraint's
transforms to the kickstart agent; kickstart_lagrangian joins the two agents. At teacher weight 0 with no warm
start the joined agent is the lagrangian agent, row for row; in a real warm start it logs both agents' metrics and
a resume restores both states."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg, run_scalars
from omegaconf import OmegaConf

import safedrive.training.trainer
from safedrive.config.checkpoint import load_checkpoint

# 256 frames in batches of 64: two warm-start batches, then PPO with the teacher weight 1.0, then 0.5
JOINED = [
    *TINY_ENVPOOL,
    "variant=kickstart_lagrangian",
    "ppo.total_frames=256",
    "variant.agent.warmup_frames=128",
    "variant.agent.kl_decay_frames=128",
    "logger=csv",
]


@pytest.fixture(scope="module")
def joined_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("kickstart_lagrangian") / "run"
    safedrive.training.trainer.train(compose_cfg(*JOINED), run)
    return run


@pytest.mark.parametrize(
    "variant, transform, constraint",
    [("kickstart_soft", "reward_blend", "alpha"), ("kickstart_hard", "safety_terminate", "collision_penalty")],
)
def test_a_joined_variant_holds_the_constraint_and_the_teacher(variant, transform, constraint):
    node = compose_cfg(f"variant={variant}").variant
    assert list(node.transforms) == [transform] and constraint in node.transforms[transform]
    assert node.agent._target_ == "safedrive.agents.kickstart.KickstartAgent"
    assert node.agent.teacher.constant == "slower" and node.name == variant


def test_kickstart_soft_trains_on_the_blended_reward(tmp_path):
    overrides = [*TINY_ENVPOOL, "variant=kickstart_soft", "variant.agent.warmup_frames=64", "logger=csv"]
    safedrive.training.trainer.train(compose_cfg(*overrides, "variant.transforms.reward_blend.alpha=0.5"), tmp_path)
    assert run_scalars(tmp_path, "kickstart/warm") == {64: 1.0, 128: 0.0}
    env_reward, reward = run_scalars(tmp_path, "train/env_reward"), run_scalars(tmp_path, "train/reward")
    assert all(reward[step] < env_reward[step] for step in reward)  # (1 - 0.5) r - 0.5 * penalties, r in [0, 1]


def test_at_weight_zero_the_joined_agent_is_the_lagrangian_agent(tmp_path):
    tiny = [*TINY_ENVPOOL, "ppo.total_frames=192", "logger=csv", "seed=3"]
    safedrive.training.trainer.train(compose_cfg(*tiny, "variant=lagrangian"), tmp_path / "lagrangian")
    zero = ["variant=kickstart_lagrangian", "variant.agent.warmup_frames=0", "variant.agent.kl_coeff=0"]
    safedrive.training.trainer.train(compose_cfg(*tiny, *zero), tmp_path / "joined")
    names = ("loss/objective", "loss/critic", "loss/cost_critic", "lagrangian/lambda", "train/reward")
    for name in names:
        assert run_scalars(tmp_path / "joined", name) == run_scalars(tmp_path / "lagrangian", name), name


def test_the_joined_run_logs_both_agents(joined_run):
    assert run_scalars(joined_run, "kickstart/kl_weight") == {64: 0.0, 128: 0.0, 192: 1.0, 256: 0.5}
    lam = run_scalars(joined_run, "lagrangian/lambda_used")
    assert lam[192] == 1.0 and set(lam) == {192, 256}  # lambda holds its init through the warm start
    assert set(run_scalars(joined_run, "loss/cost_critic")) == {192, 256}
    assert set(run_scalars(joined_run, "loss/teacher")) == {64, 128, 192, 256}
    state = load_checkpoint(joined_run / "checkpoint.pt")
    assert state["kickstart"] == {"frames": 256} and "cost_critic" in state
    assert state["lagrange"]["value"] == pytest.approx(run_scalars(joined_run, "lagrangian/lambda")[256])


def test_a_resume_restores_the_schedule_and_lambda(joined_run, tmp_path):
    """The run above cut back to its checkpoint after the first PPO batch (192 frames), then resumed: the same
    schedule, and the second PPO batch starts from the lambda the first one left."""
    run = shutil.copytree(joined_run, tmp_path / "run")
    state = load_checkpoint(run / "checkpoint.pt")
    state |= {"frames": 192, "complete": False, "history": [row for row in state["history"] if row[0] <= 192]}
    state["kickstart"]["frames"] = 192
    state["lagrange"]["value"] = run_scalars(joined_run, "lagrangian/lambda")[192]
    torch.save(state, run / "checkpoint.pt")
    safedrive.training.trainer.train(OmegaConf.load(run / "config.yaml"), run)
    assert run_scalars(run, "kickstart/kl_weight") == {64: 0.0, 128: 0.0, 192: 1.0, 256: 0.5}
    assert run_scalars(run, "lagrangian/lambda_used")[256] == run_scalars(joined_run, "lagrangian/lambda")[192]


@pytest.mark.parametrize(
    "override, message",
    [
        ("variant.agent.cost_limit=-1", "variant.agent.cost_limit=-1 is not allowed; variant.agent.cost_limit"),
        ("variant.agent.warmup_frames=-1", "variant.agent.warmup_frames=-1 is not allowed"),
        ("variant.agent.multiplier.rule=pi", "variant.agent.multiplier.rule='pi' is not allowed"),
    ],
)
def test_bad_joined_values_are_one_line(override, message):
    assert_one_line_error(["variant=kickstart_lagrangian", override], message)

"""Shield distillation: the recomputed shield action is the executed one, the term is logged, and at 0 it is
plain PPO behind the shield."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg, env_of, run_scalars
from omegaconf import OmegaConf

import safedrive.training.trainer
from safedrive.config.variants import build_agent
from safedrive.policies.reference import RandomPolicy


def test_the_recomputed_shield_action_differs_from_the_proposal_exactly_where_the_shield_intervened():
    cfg = compose_cfg(*TINY_ENVPOOL, "variant=shield_distill")
    agent = build_agent(OmegaConf.to_container(cfg.variant, resolve=True))
    env = env_of(cfg, seed=5)
    rollout = env.rollout(40, RandomPolicy(seed=0), break_when_any_done=False)
    env.close()
    target = agent.shield(rollout["observation"], rollout["action"])
    flagged = rollout["next", "shielded"].squeeze(-1)
    assert flagged.any() and (~flagged).any()
    assert torch.equal(target != rollout["action"], flagged)


def test_a_tiny_run_logs_the_term_and_weight_zero_is_the_shield_variant(tmp_path):
    tiny = [*TINY_ENVPOOL, "ppo.total_frames=192", "logger=csv", "seed=4"]
    safedrive.training.trainer.train(compose_cfg(*tiny, "variant=shield_distill"), tmp_path / "distill")
    shielded = run_scalars(tmp_path / "distill", "distill/shielded")
    assert set(shielded) == {64, 128, 192} and set(run_scalars(tmp_path / "distill", "loss/distill")) == set(shielded)
    assert shielded == pytest.approx(run_scalars(tmp_path / "distill", "train/shielded"))
    safedrive.training.trainer.train(compose_cfg(*tiny, "variant=shield"), tmp_path / "shield")
    zero = "variant.agent.distill_coeff=0"
    safedrive.training.trainer.train(compose_cfg(*tiny, "variant=shield_distill", zero), tmp_path / "zero")
    for name in ("loss/objective", "loss/critic", "train/reward", "train/shielded"):
        assert run_scalars(tmp_path / "zero", name) == run_scalars(tmp_path / "shield", name), name


@pytest.mark.parametrize(
    "override, message",
    [
        ("variant.agent.distill_coeff=-1", "variant.agent.distill_coeff=-1 is not allowed; "),
        ("+variant.agent.beta=1", "variant.agent.beta is not a known key; allowed: shield, distill_coeff"),
    ],
)
def test_bad_distill_values_are_one_line(override, message):
    assert_one_line_error(["variant=shield_distill", override], message)

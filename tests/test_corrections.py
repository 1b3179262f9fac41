"""Hindsight corrections in the teacher term (``variant.agent.corrections``): the term against its hand-written
sum, the one-line errors, a tiny run that logs the corrected share, and old runs read without the keys."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg
from hydra.utils import instantiate
from tensordict import TensorDict

import safedrive.training.trainer
from safedrive.common.errors import ConfigError
from safedrive.config.saved import upgrade
from safedrive.models.networks import policy_logits

CPU = torch.device("cpu")
KICKSTART = [
    *TINY_ENVPOOL,
    "variant=kickstart",
    "ppo.total_frames=256",
    "variant.agent.warmup_frames=128",
    "variant.agent.kl_decay_frames=null",
    "logger=csv",
]


@pytest.fixture
def corrections(tmp_path):
    path = tmp_path / "corrections.pt"
    states, actions = torch.randn(12, 70), torch.tensor([0, 2] * 6)
    torch.save({"observation": states, "action": actions, "teacher_action": torch.full((12,), 4)}, path)
    return path, states, actions


def built_agent(*overrides: str, obs_dim: int = 70):
    cfg = compose_cfg(*KICKSTART, *overrides)
    agent = instantiate(cfg.variant.agent)
    agent.build(obs_dim, 5, cfg.ppo, cfg.model, CPU)
    return agent


def cross_entropy(agent, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    batch = TensorDict({"observation": states}, [len(states)])
    return torch.nn.functional.cross_entropy(policy_logits(agent.actor, batch), actions)


def test_the_term_is_the_teachers_plus_the_corrections(corrections):
    path, states, actions = corrections
    agent = built_agent(f"variant.agent.corrections={path}", "variant.agent.corrections_coeff=0.25")
    own = TensorDict({"observation": torch.randn(8, 70), "teacher_action": torch.full((8,), 4)}, [8])
    torch.manual_seed(3)
    loss = agent.teacher_loss(own)
    torch.manual_seed(3)
    index = torch.randint(12, (8,))  # the draw the corrections' ring makes: 8 of its 12, with replacement
    expected = cross_entropy(agent, own["observation"], own["teacher_action"])
    expected = expected + 0.25 * cross_entropy(agent, states[index], actions[index])
    torch.testing.assert_close(loss, expected)
    agent.corrections_coeff = 0.0
    torch.testing.assert_close(agent.teacher_loss(own), cross_entropy(agent, own["observation"], own["teacher_action"]))
    argmax = policy_logits(agent.actor, TensorDict({"observation": states}, [12])).argmax(-1)
    assert agent.corrected() == pytest.approx(float((argmax == actions).float().mean()))
    assert built_agent().corrections is None


def test_a_tiny_run_logs_the_corrected_share(tmp_path, corrections):
    path, _, _ = corrections
    run = tmp_path / "run"
    safedrive.training.trainer.train(compose_cfg(*KICKSTART, f"variant.agent.corrections={path}"), run)
    rows = (run / "csv" / "scalars" / "kickstart" / "corrected.csv").read_text().splitlines()
    frames = [int(row.split(",")[0]) for row in rows]
    shares = [float(row.split(",")[1]) for row in rows]
    assert frames == [64, 128, 192, 256] and all(abs(share * 12 - round(share * 12)) < 1e-4 for share in shares)


def test_bad_corrections_are_one_line(tmp_path):
    allowed = "must be a corrections.pt file of safedrive.hindsight, with corrections in it"
    missing = tmp_path / "none.pt"
    assert_one_line_error(
        ["variant=kickstart", f"variant.agent.corrections={missing}"],
        f"variant.agent.corrections='{missing}' is not allowed; variant.agent.corrections {allowed}",
    )
    empty = tmp_path / "empty.pt"
    torch.save({"observation": torch.zeros(0, 70), "action": torch.zeros(0, dtype=torch.long)}, empty)
    assert_one_line_error(
        ["variant=kickstart", f"variant.agent.corrections={empty}"],
        f"variant.agent.corrections='{empty}' is not allowed",
    )
    assert_one_line_error(
        ["variant=kickstart", "variant.agent.corrections_coeff=-1"],
        "variant.agent.corrections_coeff=-1 is not allowed; variant.agent.corrections_coeff must be",
    )


def test_corrections_of_another_width_are_refused_at_build(corrections):
    path, _, _ = corrections
    with pytest.raises(ConfigError, match="its states are 70 wide, the env's 35"):
        built_agent(f"variant.agent.corrections={path}", obs_dim=35)


def test_a_run_saved_before_the_keys_trained_without_corrections():
    agent = upgrade({"variant": {"agent": {"_target_": "safedrive.agents.kickstart.KickstartAgent"}}})
    assert agent["variant"]["agent"]["corrections"] is None
    assert agent["variant"]["agent"]["corrections_coeff"] == 1.0

"""DAgger's aggregated dataset (``variant.agent.aggregate``): the ring by hand, the teacher term drawn from it, a
tiny run's saved dataset, and a checkpoint round trip."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg
from hydra.utils import instantiate
from tensordict import TensorDict

import safedrive.training.trainer
from safedrive.agents.aggregate import Aggregate
from safedrive.config.checkpoint import load_checkpoint
from safedrive.models.networks import policy_logits
from safedrive.policies.teacher import Teacher

CPU = torch.device("cpu")
# 256 frames in batches of 64: two warm-start batches, then PPO with the teacher term held at 1
AGGREGATE = [
    *TINY_ENVPOOL,
    "variant=kickstart",
    "ppo.total_frames=256",
    "variant.agent.warmup_frames=128",
    "variant.agent.kl_decay_frames=null",
    "logger=csv",
]


def test_the_ring_by_hand():
    ring = Aggregate(capacity=4, obs_dim=1, device=CPU)
    ring.add(torch.tensor([[10.0], [11.0], [12.0]]), torch.tensor([0, 1, 2]))
    assert len(ring) == 3 and int(ring.added) == 3 and ring.labels().tolist() == [0, 1, 2]  # the filled slots
    # only the filled slots are drawn: never the fourth, still zero
    assert set(ring.sample(200, torch.Generator().manual_seed(1))["teacher_action"].tolist()) == {0, 1, 2}
    ring.add(torch.tensor([[13.0], [14.0]]), torch.tensor([3, 4]))  # slot 3, then over the oldest (slot 0)
    assert ring.observation[:, 0].tolist() == [14.0, 11.0, 12.0, 13.0] and ring.teacher_action.tolist() == [4, 1, 2, 3]
    # more than it holds: the last four stay, in the slots that adding the six one by one gives (from slot 1)
    ring.add(torch.arange(20.0, 26.0)[:, None], torch.arange(6))
    assert ring.observation[:, 0].tolist() == [23.0, 24.0, 25.0, 22.0] and len(ring) == 4 and int(ring.added) == 11
    ring.add(torch.tensor([[30.0]]), torch.tensor([10]))  # over the oldest, 22, in slot 3
    assert ring.observation[:, 0].tolist() == [23.0, 24.0, 25.0, 30.0]
    sample = ring.sample(50, torch.Generator().manual_seed(2))
    assert (sample["observation"][:, 0] == 20.0 + sample["teacher_action"]).all()  # each state keeps its label


def built_agent(*overrides: str):
    cfg = compose_cfg(*AGGREGATE, *overrides)
    agent = instantiate(cfg.variant.agent)
    agent.build(70, 5, cfg.ppo, cfg.model, CPU)
    return agent


def test_the_teacher_term_is_drawn_from_the_aggregate():
    """With an aggregate, a minibatch's own states do not enter the teacher term: as many states drawn from the
    aggregate do, under the same random stream."""
    agent = built_agent("variant.agent.aggregate=100")
    states = torch.randn(30, 70)
    agent.aggregate.add(states, torch.randint(5, (30,)))
    own = TensorDict({"observation": torch.randn(8, 70), "teacher_action": torch.zeros(8, dtype=torch.long)}, [8])
    torch.manual_seed(5)
    loss = agent.teacher_loss(own)
    torch.manual_seed(5)
    drawn = agent.aggregate.sample(8)
    expected = torch.nn.functional.cross_entropy(policy_logits(agent.actor, drawn), drawn["teacher_action"])
    torch.testing.assert_close(loss, expected)
    plain = built_agent()
    assert plain.aggregate is None
    expected = torch.nn.functional.cross_entropy(policy_logits(plain.actor, own), own["teacher_action"])
    torch.testing.assert_close(plain.teacher_loss(own), expected)


def test_a_tiny_run_saves_every_state_with_its_teachers_label(tmp_path):
    run = tmp_path / "run"
    safedrive.training.trainer.train(compose_cfg(*AGGREGATE, "variant.agent.aggregate=200"), run)
    saved = load_checkpoint(run / "checkpoint.pt")["kickstart"]["aggregate"]
    assert int(saved["added"]) == 256 and saved["observation"].shape == (200, 70)
    ring = Aggregate(200, 70, CPU)
    ring.load_state_dict(saved)
    assert (ring.observation.abs().sum(-1) > 0).all()  # every slot filled: the ring went round
    assert (Teacher(3, constant="slower", shield=True)(ring.observation) == ring.teacher_action).all()


def test_a_checkpoint_round_trip_restores_the_aggregate():
    agent = built_agent("variant.agent.aggregate=50")
    agent.aggregate.add(torch.randn(70, 70), torch.randint(5, (70,)))
    resumed = built_agent("variant.agent.aggregate=50")
    resumed.load_state_dict(agent.state_dict())
    assert int(resumed.aggregate.added) == 70
    torch.testing.assert_close(resumed.aggregate.observation, agent.aggregate.observation)
    torch.testing.assert_close(resumed.aggregate.teacher_action, agent.aggregate.teacher_action)


@pytest.mark.parametrize("value, shown", [("0", "0"), ("1.5", "1.5"), ("many", "'many'")])
def test_a_bad_aggregate_is_one_line(value, shown):
    assert_one_line_error(
        ["variant=kickstart", f"variant.agent.aggregate={value}"],
        f"variant.agent.aggregate={shown} is not allowed; variant.agent.aggregate must be a positive integer, or null",
    )

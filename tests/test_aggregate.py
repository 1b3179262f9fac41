"""DAgger's aggregated dataset (``variant.agent.aggregate``, a torchrl ``ReplayBuffer``): its contents by hand, the
teacher term drawn from it, a tiny run's saved dataset, a checkpoint round trip, and a ring saved before it."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg
from hydra.utils import instantiate
from tensordict import TensorDict

import safedrive.training.trainer
from safedrive.agents.aggregate import add, contents, dagger_dataset, dataset_state, from_state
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


def held(data) -> list[float]:
    return contents(data)[0][:, 0].tolist()


def test_the_dataset_by_hand():
    data = dagger_dataset(capacity=4, obs_dim=1, device=CPU)
    add(data, torch.tensor([[10.0], [11.0], [12.0]]), torch.tensor([0, 1, 2]))
    assert len(data) == 3 and contents(data)[1].tolist() == [0, 1, 2]  # the filled slots
    # only the filled slots are drawn: never the fourth
    torch.manual_seed(1)
    assert set(data.sample(200)["teacher_action"].tolist()) == {0, 1, 2}
    add(data, torch.tensor([[13.0], [14.0]]), torch.tensor([3, 4]))  # slot 3, then over the oldest (slot 0)
    assert held(data) == [14.0, 11.0, 12.0, 13.0] and contents(data)[1].tolist() == [4, 1, 2, 3]
    # more than it holds: the last four stay, in the slots that adding the six one by one gives (from slot 1)
    add(data, torch.arange(20.0, 26.0)[:, None], torch.arange(6))
    assert held(data) == [23.0, 24.0, 25.0, 22.0] and len(data) == 4
    add(data, torch.tensor([[30.0]]), torch.tensor([10]))  # over the oldest, 22, in slot 3
    assert held(data) == [23.0, 24.0, 25.0, 30.0]
    sample = data.sample(50)
    assert (sample["observation"][:, 0] == 20.0 + sample["teacher_action"]).all()  # each state keeps its label


def test_a_part_filled_dataset_saves_zeros_beyond_its_states():
    """The storage is allocated and zeroed at once: two datasets of the same states save the same tensors."""
    one, two = dagger_dataset(5, 2, CPU), dagger_dataset(5, 2, CPU)
    for data in (one, two):
        add(data, torch.ones(2, 2), torch.tensor([1, 2]))
    saved = [from_state(dataset_state(data), CPU).storage[:5]["observation"] for data in (one, two)]
    assert torch.equal(saved[0], saved[1]) and saved[0][2:].abs().sum() == 0


def test_a_ring_saved_before_the_replay_buffer_is_read_oldest_first():
    """A checkpoint of the earlier ring (its buffers ``observation``, ``teacher_action``, ``added``): 6 states
    added to 4 slots leave 2, 3, 4, 5 in slots 2, 3, 0, 1; they come back in that age order."""
    ring = {
        "observation": torch.tensor([[4.0], [5.0], [2.0], [3.0]]),
        "teacher_action": torch.tensor([4, 0, 2, 3]),
        "added": torch.tensor(6),
    }
    data = from_state(ring, CPU)
    assert held(data) == [2.0, 3.0, 4.0, 5.0] and contents(data)[1].tolist() == [2, 3, 4, 0]
    part = from_state({**ring, "added": torch.tensor(2)}, CPU)  # two added: slots 0 and 1
    assert held(part) == [4.0, 5.0] and part.storage.max_size == 4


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
    add(agent.aggregate, states, torch.randint(5, (30,)))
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
    saved = from_state(load_checkpoint(run / "checkpoint.pt")["kickstart"]["aggregate"], CPU)
    observation, teacher_action = contents(saved)
    assert len(saved) == 200 and observation.shape == (200, 70)  # 256 states visited, the last 200 kept
    assert (observation.abs().sum(-1) > 0).all()  # every slot filled: the buffer went round
    assert (Teacher(3, constant="slower", shield=True)(observation) == teacher_action).all()


def test_a_checkpoint_round_trip_restores_the_aggregate():
    agent = built_agent("variant.agent.aggregate=50")
    add(agent.aggregate, torch.randn(70, 70), torch.randint(5, (70,)))
    resumed = built_agent("variant.agent.aggregate=50")
    resumed.load_state_dict(agent.state_dict())
    assert len(resumed.aggregate) == 50
    for mine, theirs in zip(contents(resumed.aggregate), contents(agent.aggregate), strict=True):
        torch.testing.assert_close(mine, theirs)
    # the next states go where the unbroken dataset puts them: over the same oldest slots
    more, labels = torch.randn(7, 70), torch.randint(5, (7,))
    add(agent.aggregate, more, labels)
    add(resumed.aggregate, more, labels)
    torch.testing.assert_close(contents(resumed.aggregate)[0], contents(agent.aggregate)[0])


@pytest.mark.parametrize("value, shown", [("0", "0"), ("1.5", "1.5"), ("many", "'many'")])
def test_a_bad_aggregate_is_one_line(value, shown):
    assert_one_line_error(
        ["variant=kickstart", f"variant.agent.aggregate={value}"],
        f"variant.agent.aggregate={shown} is not allowed; variant.agent.aggregate must be a positive integer, or null",
    )

"""model=attention: the ego-attention encoder ignores absent vehicles and the order of the others, checks its keys,
and trains inside the collector on both backends."""

from __future__ import annotations

import pytest
import torch
from conftest import FAST, TINY_ENVPOOL, TINY_PPO, assert_one_line_error, compose_cfg, run_scalars
from tensordict import TensorDict
from torch import nn

import safedrive.training.trainer
from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.cli import check_command_line
from safedrive.models.networks import EgoAttention, make_actor, make_critic
from safedrive.policies.reference import load_policy, policy_shape

ATTENTION = {
    "name": "attention",
    "embed_sizes": [32, 32],
    "heads": 2,
    "depth": 2,
    "hidden_sizes": [32],
    "activation": "relu",
    "obs_norm": False,
}


def observations(n: int = 16, vehicles: int = 10, present: int = 6, seed: int = 0) -> torch.Tensor:
    """``n`` observations ``[vehicles, 7]``: the ego and ``present - 1`` others present, the other rows zero."""
    generator = torch.Generator().manual_seed(seed)
    rows = torch.zeros(n, vehicles, 7)
    rows[:, :present, 1:] = torch.rand(n, present, 6, generator=generator) * 2 - 1
    rows[:, :present, 0] = 1.0
    return rows


def logits(net: nn.Module, rows: torch.Tensor) -> torch.Tensor:
    return net(TensorDict({"observation": rows.flatten(1)}, [rows.shape[0]]))["logits"]


@pytest.mark.parametrize("obs_norm", [False, True])
def test_absent_vehicles_do_not_change_the_output(obs_norm):
    actor = make_actor(70, 5, ATTENTION | {"obs_norm": obs_norm})
    rows = observations()
    if obs_norm:  # statistics that are not the identity
        [norm] = [m for m in actor.modules() if type(m).__name__ == "RunningNorm"]
        norm.update(rows.reshape(-1, 70) * 3 + 1)
    filled = rows.clone()
    filled[:, 6:, 1:] = torch.randn(16, 4, 6) * 5  # anything in the absent rows (presence 0)
    torch.testing.assert_close(logits(actor.module[0], filled), logits(actor.module[0], rows), rtol=0, atol=1e-6)
    changed = rows.clone()
    changed[:, 3, 1] += 0.5  # a present vehicle moved: the output moves
    assert not torch.allclose(logits(actor.module[0], changed), logits(actor.module[0], rows), atol=1e-4)


def test_permuting_the_other_vehicles_does_not_change_the_output():
    critic = make_critic(70, ATTENTION)
    rows = observations(present=10)
    order = torch.tensor([0, 7, 3, 9, 1, 5, 2, 8, 6, 4])  # the ego stays first
    value = critic(TensorDict({"observation": rows.flatten(1)}, [16]))["state_value"]
    shuffled = critic(TensorDict({"observation": rows[:, order].flatten(1)}, [16]))["state_value"]
    torch.testing.assert_close(shuffled, value, rtol=0, atol=1e-6)
    swapped = rows.clone()
    swapped[:, [0, 1]] = rows[:, [1, 0]]  # another vehicle as the ego: another query
    other = critic(TensorDict({"observation": swapped.flatten(1)}, [16]))["state_value"]
    assert not torch.allclose(other, value, atol=1e-4)


def test_its_shape_follows_the_keys():
    net = EgoAttention(7, 5, embed_sizes=[48, 64], heads=4, depth=3, hidden_sizes=[32, 16], activation="tanh")
    linear = [(m.in_features, m.out_features) for m in net.embed.modules() if isinstance(m, nn.Linear)]
    assert linear == [(7, 48), (48, 64)]
    assert [layer.num_heads for layer in net.attention] == [4, 4, 4]
    assert [layer.embed_dim for layer in net.attention] == [64, 64, 64]
    head = [(m.in_features, m.out_features) for m in net.head.modules() if isinstance(m, nn.Linear)]
    assert head == [(64, 32), (32, 16), (16, 5)]
    assert any(isinstance(m, nn.Tanh) for m in net.modules())
    assert net(torch.zeros(3, 4, 70)).shape == (3, 4, 5)  # any batch shape


@pytest.mark.slow
@pytest.mark.parametrize("backend", [TINY_ENVPOOL, [*FAST, *TINY_PPO, "progress=false"]], ids=["envpool", "gym"])
def test_a_tiny_attention_run_trains_in_the_collector_and_evaluates(backend, tmp_path):
    run = tmp_path / "run"
    cfg = compose_cfg(*backend, "model=attention", "model.embed_sizes=[16]", "model.hidden_sizes=[16]", "logger=csv")
    safedrive.training.trainer.train(cfg, run)
    state = load_checkpoint(run / "checkpoint.pt")
    assert any(".attention.0." in key for key in state["policy"]) and state["config"]["model"]["name"] == "attention"
    frames = sorted(run_scalars(run, "loss/objective"))
    assert frames == list(range(64, state["frames"] + 1, 64)) and state["complete"]
    assert policy_shape(state) == (70, 5)
    policy = load_policy(run / "checkpoint.pt")  # the evaluation's loader rebuilds the encoder
    action = policy(TensorDict({"observation": observations(4).flatten(1)}, [4]))["action"]
    assert action.shape == (4,) and ((action >= 0) & (action < 5)).all()


@pytest.mark.parametrize(
    "override, message",
    [
        ("model.name=transformer", "model.name='transformer' is not allowed; model.name must be one of ['mlp', 'atten"),
        ("model.heads=3", "model.heads=3 is not allowed; model.heads must be a divisor of model.embed_sizes[-1]=64"),
        ("model.depth=0", "model.depth=0 is not allowed; model.depth must be a positive integer"),
        ("model.embed_sizes=[]", "model.embed_sizes=[] is not allowed; model.embed_sizes must be one or more layer"),
        ("model.embed_sizes=[64,0]", "model.embed_sizes[1]=0 is not allowed"),
    ],
)
def test_bad_attention_keys_are_one_line(override, message):
    assert_one_line_error(["model=attention", override], message)


def test_attention_keys_on_an_mlp_are_refused():
    with pytest.raises(ConfigError) as info:
        check_command_line(["model.heads=2"])
    assert str(info.value).startswith("model.heads=2 is not allowed; model.heads must be 0 with model.name=mlp")

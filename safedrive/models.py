"""Policy and value networks: separate MLPs, a categorical policy over the meta-actions."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


def make_actor(obs_dim: int, n_actions: int, hidden_sizes: Sequence[int], activation: str) -> ProbabilisticActor:
    """A categorical policy: observation -> logits -> an action index in ``[0, n_actions)``."""
    net = MLP(
        in_features=obs_dim,
        out_features=n_actions,
        num_cells=list(hidden_sizes),
        activation_class=ACTIVATIONS[activation],
    )
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )


def make_critic(
    obs_dim: int, hidden_sizes: Sequence[int], activation: str, out_key: str = "state_value"
) -> ValueOperator:
    """A state-value network: observation -> ``out_key`` (``state_value``; the cost critic: ``cost_value``)."""
    net = MLP(
        in_features=obs_dim,
        out_features=1,
        num_cells=list(hidden_sizes),
        activation_class=ACTIVATIONS[activation],
    )
    return ValueOperator(net, in_keys=["observation"], out_keys=[out_key])

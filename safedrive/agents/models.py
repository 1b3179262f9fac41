"""Policy and value networks: separate MLPs, a categorical policy over the meta-actions."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator

ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}


class RunningNorm(nn.Module):
    """Standardises its input by a running mean and variance over everything it was shown (``update``).

    The statistics are buffers, so they travel in the network's ``state_dict`` (the checkpoint) and the
    evaluation sees what training saw. ``update`` merges a batch's moments into the running ones (Chan et
    al.'s parallel formula); the forward pass uses the statistics as they are.

    Examples:
        >>> norm = RunningNorm(2)
        >>> norm.update(torch.tensor([[0.0, 10.0], [2.0, 30.0]]))
        >>> norm(torch.tensor([[1.0, 20.0]])).tolist()
        [[0.0, 0.0]]
        >>> [round(v, 3) for v in norm(torch.tensor([[2.0, 30.0]]))[0].tolist()]  # std 1 and 10
        [1.0, 1.0]
    """

    def __init__(self, dim: int, clip: float = 10.0, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("var", torch.ones(dim))
        self.register_buffer("count", torch.zeros(()))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1]).to(self.mean.dtype)
        n, mean, var = x.shape[0], x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        m2 = self.var * self.count + var * n + delta.pow(2) * self.count * n / total
        self.mean += delta * n / total
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / (self.var + self.eps).sqrt()).clamp(-self.clip, self.clip)


def _mlp(obs_dim: int, out: int, hidden_sizes: Sequence[int], activation: str, obs_norm: bool) -> nn.Module:
    net = MLP(
        in_features=obs_dim, out_features=out, num_cells=list(hidden_sizes), activation_class=ACTIVATIONS[activation]
    )
    return nn.Sequential(RunningNorm(obs_dim), net) if obs_norm else net


def norms(*modules: nn.Module) -> list[RunningNorm]:
    """The :class:`RunningNorm` layers inside ``modules``."""
    return [layer for module in modules for layer in module.modules() if isinstance(layer, RunningNorm)]


def make_actor(
    obs_dim: int, n_actions: int, hidden_sizes: Sequence[int], activation: str, obs_norm: bool = False
) -> ProbabilisticActor:
    """A categorical policy: observation (standardised if ``obs_norm``) -> logits -> an action index."""
    net = _mlp(obs_dim, n_actions, hidden_sizes, activation, obs_norm)
    return ProbabilisticActor(
        TensorDictModule(net, in_keys=["observation"], out_keys=["logits"]),
        in_keys=["logits"],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
    )


def make_critic(
    obs_dim: int, hidden_sizes: Sequence[int], activation: str, out_key: str = "state_value", obs_norm: bool = False
) -> ValueOperator:
    """A state-value network: observation -> ``out_key`` (``state_value``; the cost critic: ``cost_value``)."""
    net = _mlp(obs_dim, 1, hidden_sizes, activation, obs_norm)
    return ValueOperator(net, in_keys=["observation"], out_keys=[out_key])

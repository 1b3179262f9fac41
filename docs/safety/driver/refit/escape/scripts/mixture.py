"""An actor with a danger head of its own: the student's actor, and a small network on the observation (and its
closing rates) with three heads: ``danger`` (the time to collision ahead is under 5 s), ``escape`` (at a danger
state, the student's action crashes and another does not) and ``choice`` (which action escapes). The policy is
the mixture ``(1 - g) * student + g * choice`` with the gate ``g = sigmoid(danger) * sigmoid(escape)`` (an
ensemble's mean): one network, with no rule of its own, whose greedy action is the argmax of the mixture."""

from pathlib import Path

import torch
from common import feats
from tensordict import TensorDict
from torch import nn

from safedrive.envs.highway import N_ACTIONS
from safedrive.models.networks import policy_logits

WIDTHS = (128, 64)


class Heads(nn.Module):
    """The danger, escape and choice heads on one trunk, with the features' standardisation as buffers."""

    def __init__(self, mu: torch.Tensor, sd: torch.Tensor, widths: tuple[int, ...] = WIDTHS) -> None:
        super().__init__()
        self.register_buffer("mu", mu.clone())
        self.register_buffer("sd", sd.clone())
        layers, width = [], mu.shape[0]
        for w in widths:
            layers += [nn.Linear(width, w), nn.ReLU()]
            width = w
        self.trunk = nn.Sequential(*layers)
        self.out = nn.Linear(width, 2 + N_ACTIONS)

    def logits(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Flat observations ``[N, 70]``: the danger and escape logits ``[N]`` and the choice logits ``[N, 5]``."""
        out = self.out(self.trunk((feats(obs) - self.mu) / self.sd))
        return out[:, 0], out[:, 1], out[:, 2:]

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The gate ``[N]`` and the choice's probabilities ``[N, 5]``."""
        danger, escape, choice = self.logits(obs)
        return danger.sigmoid() * escape.sigmoid(), choice.softmax(-1)


class Ensemble(nn.Module):
    """Several heads fitted alike from different initial weights: the mean of their gates and choices."""

    def __init__(self, members: list[Heads]) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        gates, choices = zip(*[member(obs) for member in self.members], strict=True)
        return torch.stack(gates).mean(0), torch.stack(choices).mean(0)


class Mixture(nn.Module):
    """The student's actor and the heads as one policy: ``forward`` gives the mixture's logits, its gate and the
    student's own probabilities."""

    def __init__(self, actor: nn.Module, heads: Heads | Ensemble) -> None:
        super().__init__()
        self.actor, self.heads = actor, heads

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        student = policy_logits(self.actor, TensorDict({"observation": obs}, [obs.shape[0]])).softmax(-1)
        g, choice = self.heads(obs)
        return ((1 - g[:, None]) * student + g[:, None] * choice).clamp_min(1e-12).log(), g, student


def load_heads(path: str | Path) -> Heads | Ensemble:
    """fit_mixture.py's output: one member's heads, or the ensemble of several."""
    saved = torch.load(path, weights_only=True)
    members = []
    for state in saved["members"]:
        heads = Heads(saved["mu"], saved["sd"], tuple(saved["widths"]))
        heads.load_state_dict(state)
        members.append(heads)
    return members[0] if len(members) == 1 else Ensemble(members)

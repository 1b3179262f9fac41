"""DAgger's dataset (Ross et al. 2011): the states the collector visited, each labelled with the teacher's action.

The kickstart agent's ``aggregate`` key keeps one of these. Its teacher term is then computed on minibatches drawn
from every state visited so far (up to ``aggregate`` of them, the oldest dropped first), not on the current batch
alone, so that the policy keeps imitating the teacher on the states of its earlier selves.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import nn


class Aggregate(nn.Module):
    """A ring of the last ``capacity`` states and their teacher actions. Its contents are buffers, so that a
    checkpoint saves them and a resume restores them.

    Args:
        capacity: the states kept, >= 1.
        obs_dim: the width of a flat observation.
        device: where the states are kept.

    Examples:
        >>> ring = Aggregate(capacity=3, obs_dim=2, device=torch.device("cpu"))
        >>> states = torch.arange(8.0).reshape(4, 2)  # state k is (2k, 2k + 1), and the teacher's action is k
        >>> ring.add(states[:2], torch.tensor([0, 1]))
        >>> ring.add(states[2:], torch.tensor([2, 3]))
        >>> len(ring), ring.teacher_action.tolist()  # the oldest of the four is gone
        (3, [3, 1, 2])
        >>> sample = ring.sample(5, torch.Generator().manual_seed(0))
        >>> sample.batch_size, bool((sample["observation"][:, 0] == 2 * sample["teacher_action"]).all())
        (torch.Size([5]), True)
    """

    def __init__(self, capacity: int, obs_dim: int, device: torch.device) -> None:
        super().__init__()
        self.capacity = capacity
        self.register_buffer("observation", torch.zeros(capacity, obs_dim, device=device))
        self.register_buffer("teacher_action", torch.zeros(capacity, dtype=torch.long, device=device))
        self.register_buffer("added", torch.zeros((), dtype=torch.long, device=device))  # states added so far

    def __len__(self) -> int:
        return int(min(int(self.added), self.capacity))

    def add(self, observation: torch.Tensor, teacher_action: torch.Tensor) -> None:
        """Adds a batch of states (any leading shape) with their teacher actions, over the oldest."""
        observation = observation.reshape(-1, self.observation.shape[-1])
        teacher_action = teacher_action.reshape(-1)
        count = teacher_action.shape[0]
        kept = min(count, self.capacity)  # the slots each state would take, added one by one: the last ones stay
        start = int(self.added) + count - kept
        slots = (start + torch.arange(kept, device=self.observation.device)) % self.capacity
        self.observation[slots] = observation[count - kept :].to(self.observation.dtype)
        self.teacher_action[slots] = teacher_action[count - kept :].to(torch.long)
        self.added += count

    def labels(self) -> torch.Tensor:
        """The teacher actions of the states held, in slot order."""
        return self.teacher_action[: len(self)]

    def sample(self, size: int, generator: torch.Generator | None = None) -> TensorDict:
        """``size`` states drawn uniformly, with replacement, with their teacher actions."""
        index = torch.randint(len(self), (size,), generator=generator, device=self.observation.device)
        return TensorDict(
            {"observation": self.observation[index], "teacher_action": self.teacher_action[index]}, batch_size=[size]
        )

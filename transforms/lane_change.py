"""A reward term on lane-change actions: highway-env's ``lane_change_reward``, which its highway reward omits."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from transforms.args import Number, check

__all__ = ["LaneChangeReward"]


class LaneChangeReward(Transform):
    """Adds ``reward`` to the reward of every step whose action is a lane change.

    highway-env's configs list a ``lane_change_reward`` (Table 1 of the paper: -0.05), and its merge env pays it
    for the meta-actions ``LANE_LEFT`` and ``LANE_RIGHT``; the highway env's reward leaves it out. This transform
    puts the term back, on the action taken, whether or not the lane actually changes (a ``LANE_LEFT`` in the
    leftmost lane is charged too, as in the merge env). It keeps no state; the reward spec is unchanged.

    The action is read from the step's input (the root of the tensordict that ``_step`` receives), as a categorical
    index or as a one-hot vector over the actions.

    Args:
        reward: the term added on a lane-change step, finite (negative for a cost).

    Keyword Args:
        lane_actions: the action indices that change lanes. Defaults to ``(0, 2)``, highway-env's
            ``DiscreteMetaAction`` ``LANE_LEFT`` and ``LANE_RIGHT``.
        action_key: the action entry. Defaults to ``"action"``.
        reward_key: the reward entry to rewrite. Defaults to ``"reward"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> charge = LaneChangeReward(reward=-0.05)
        >>> root = TensorDict({"action": torch.tensor([0, 1, 2, 4])}, [4])  # LEFT, IDLE, RIGHT, SLOWER
        >>> step = TensorDict({"reward": torch.full((4, 1), 0.8)}, [4])
        >>> charge._step(root, step)["reward"].squeeze(-1)
        tensor([0.7500, 0.8000, 0.7500, 0.8000])
        >>> one_hot = TensorDict({"action": torch.nn.functional.one_hot(torch.tensor([2, 3]), 5)}, [2])
        >>> charge._step(one_hot, TensorDict({"reward": torch.ones(2, 1)}, [2]))["reward"].squeeze(-1)
        tensor([0.9500, 1.0000])
    """

    invertible = False

    def __init__(
        self,
        reward: float,
        *,
        lane_actions: Sequence[int] = (0, 2),
        action_key: NestedKey = "action",
        reward_key: NestedKey = "reward",
    ) -> None:
        self.reward = float(check("reward", reward, Number()))
        super().__init__(in_keys=[action_key], out_keys=[reward_key])
        self.lane_actions = tuple(int(action) for action in lane_actions)
        self.action_key, self.reward_key = action_key, reward_key

    def _changes_lane(self, action: torch.Tensor, batch_dims: int) -> torch.Tensor:
        index = action.argmax(-1) if action.dim() > batch_dims else action
        return torch.isin(index, torch.tensor(self.lane_actions, device=index.device))

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        reward = next_tensordict.get(self.reward_key)
        changes = self._changes_lane(tensordict.get(self.action_key), tensordict.batch_dims)
        next_tensordict.set(self.reward_key, reward + self.reward * changes.reshape(reward.shape).to(reward.dtype))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """On stored data: rewrites ``("next", reward_key)`` from the stored action."""
        self._step(tensordict, tensordict.get("next"))
        return tensordict

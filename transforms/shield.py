"""A shield between the agent and the env: an unsafe action is replaced by a safe one before the env acts."""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Categorical, Composite
from torchrl.envs.transforms import Transform

from transforms._reset import reset_entry
from transforms.args import NON_NEGATIVE, check

__all__ = ["ActionShield"]


class ActionShield(Transform):
    """Executes ``shield(observation, action)`` instead of the agent's action, and flags where they differ.

    A shield (Alshiekh et al. 2018, "Safe Reinforcement Learning via Shielding") sits between the agent
    and the env: given the observation and the proposed action, it returns the proposed action where
    that is safe and a safe one where it is not. The shield is part of the environment the agent
    learns in: the rollout keeps the agent's own ``action`` (so PPO's importance ratios stay those of
    the agent's policy), and only the env sees the shielded one. The ``out_key`` flag (``True`` where
    the executed action differs from the proposed one) is written into ``"next"``, shaped like the
    reward. ``penalty`` is subtracted from the reward at each flagged step: the shield's "punishment",
    which teaches the agent to propose safe actions itself.

    The shield stays on at evaluation (``acts_in_deployment``): the deployed policy is the agent and
    its shield together. ``safedrive.evaluate --bare`` measures the agent alone.

    Args:
        shield: a callable ``(observation, action) -> action`` that returns the action to execute, of
            the proposed action's shape and dtype (e.g. :class:`safedrive.policies.rule.TTCShield`).
        penalty: subtracted from the reward where the shield intervened. Must be finite and ``>= 0``.
            Defaults to ``0.0``.

    Keyword Args:
        observation_key: what the shield reads. Defaults to ``"observation"``.
        action_key: the action entry. Defaults to ``"action"``.
        out_key: the intervention flag. Defaults to ``"shielded"``.
        reward_key: the reward the penalty applies to. Defaults to ``"reward"``.
        reset_key: the partial-reset mask. Defaults to ``"_reset"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> never_two = lambda observation, action: torch.where(action == 2, torch.zeros_like(action), action)
        >>> shield = ActionShield(never_two, penalty=0.5)
        >>> data = TensorDict({"observation": torch.zeros(3, 4), "action": torch.tensor([1, 2, 0])}, [3])
        >>> executed = shield.inv(data)
        >>> executed["action"].tolist(), executed["shielded"].squeeze(-1).tolist()
        ([1, 0, 0], [False, True, False])
        >>> data["action"].tolist()  # the agent's own action is left as it was
        [1, 2, 0]
        >>> step = shield._step(executed, TensorDict({"reward": torch.ones(3, 1)}, [3]))
        >>> step["reward"].squeeze(-1).tolist()
        [1.0, 0.5, 1.0]
    """

    invertible = True
    acts_in_deployment = True

    def __init__(
        self,
        shield: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
        penalty: float = 0.0,
        *,
        observation_key: NestedKey = "observation",
        action_key: NestedKey = "action",
        out_key: NestedKey = "shielded",
        reward_key: NestedKey = "reward",
        reset_key: NestedKey = "_reset",
    ) -> None:
        if not callable(shield):
            raise TypeError(f"shield must be callable (observation, action) -> action, got {type(shield).__name__}")
        check("penalty", penalty, NON_NEGATIVE)
        super().__init__(in_keys=[], out_keys=[out_key])
        self.shield = shield
        self.penalty = float(penalty)
        self.observation_key, self.action_key = observation_key, action_key
        self.reward_key, self.reset_key = reward_key, reset_key

    def _flag_shape(self, tensordict: TensorDictBase) -> torch.Size:
        return torch.Size((*tensordict.batch_size, 1))

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(self.action_key)
        executed = self.shield(tensordict.get(self.observation_key), action)
        if executed.shape != action.shape:
            raise ValueError(f"the shield returned an action of shape {executed.shape}, expected {action.shape}")
        changed = (executed != action).reshape(*tensordict.batch_size, -1).any(-1, keepdim=True)
        tensordict.set(self.action_key, executed.to(action.dtype))
        tensordict.set(self.out_keys[0], changed)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        changed = tensordict.get(self.out_keys[0], None)
        if changed is None:  # a step the inverse pass did not see (e.g. a skipped env)
            changed = torch.zeros(self._flag_shape(next_tensordict), dtype=torch.bool)
        next_tensordict.set(self.out_keys[0], changed)
        if self.penalty:
            reward = next_tensordict.get(self.reward_key)
            penalty = self.penalty * changed.reshape(reward.shape).to(reward.dtype)
            next_tensordict.set(self.reward_key, reward - penalty)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        zeros = torch.zeros(self._flag_shape(tensordict_reset), dtype=torch.bool)
        return reset_entry(tensordict, tensordict_reset, self.out_keys[0], zeros, self.reset_key)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = Categorical(
            2, shape=(*observation_spec.shape, 1), dtype=torch.bool, device=observation_spec.device
        )
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """On stored data the executed actions are unknown: the transform leaves it as it is."""
        return tensordict

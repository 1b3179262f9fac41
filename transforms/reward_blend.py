"""Soft safety constraint: unsafe events blended into the reward."""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite

from transforms.args import NON_NEGATIVE, Number, OneOf, check
from transforms.episode import EpisodeSum

__all__ = ["RewardBlend"]

COUNT_MODES = ("step", "cumulative")


class RewardBlend(EpisodeSum):
    r"""Blends unsafe-event penalties into the reward (soft-constrained PPO).

    .. math::

        r_{total} = (1 - \alpha)\, r - \alpha\,(\lambda_c\, n_{col} + \lambda_d\, n_{dev})

    The events are read from boolean entries of the step (``collision_key`` and
    ``deviation_key``). With ``count="step"`` the counts are this step's events, so
    the penalty is charged on the transition where the event happened. With
    ``count="cumulative"`` they are the running counts since the episode started,
    so every transition after an event keeps paying for it.

    In cumulative mode the running counts are kept as entries ``count_keys`` (their
    own names, so that a :class:`SafetyTerminate` in the same chain keeps its own),
    registered in the observation and state specs and zeroed on reset where
    ``"_reset"`` is ``True``. In step mode the transform keeps no state.

    Args:
        alpha: the blending coefficient, in ``[0, 1)``.
        collision_penalty: :math:`\lambda_c`, ``>= 0``.
        deviation_penalty: :math:`\lambda_d`, ``>= 0``.
        count: ``"step"`` or ``"cumulative"``.

    Keyword Args:
        reward_key: the reward entry to rewrite. Defaults to ``"reward"``.
        collision_key: boolean collision entry. Defaults to ``"collision"``.
        deviation_key: boolean deviation entry. Defaults to ``"deviation"``.
        count_keys: entries for the running counts (cumulative mode). Defaults to
            ``("blend_n_col", "blend_n_dev")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> blend = RewardBlend(alpha=0.3, collision_penalty=3.0, deviation_penalty=1.0)
        >>> root = TensorDict({}, [2])  # step mode: no running counts
        >>> step = TensorDict({
        ...     "reward": torch.tensor([[1.0], [0.5]]),
        ...     "collision": torch.tensor([[True], [False]]),
        ...     "deviation": torch.tensor([[False], [False]]),
        ... }, [2])
        >>> blend._step(root, step)["reward"].squeeze(-1)  # 0.7 * 1 - 0.3 * 3 ; 0.7 * 0.5
        tensor([-0.2000,  0.3500])
    """

    def __init__(
        self,
        alpha: float,
        collision_penalty: float,
        deviation_penalty: float,
        count: Literal["step", "cumulative"] = "step",
        *,
        reward_key: NestedKey = "reward",
        collision_key: NestedKey = "collision",
        deviation_key: NestedKey = "deviation",
        count_keys: tuple[NestedKey, NestedKey] = ("blend_n_col", "blend_n_dev"),
    ) -> None:
        check("alpha", alpha, Number(0, 1, high_open=True))
        check("collision_penalty", collision_penalty, NON_NEGATIVE)
        check("deviation_penalty", deviation_penalty, NON_NEGATIVE)
        check("count", count, OneOf(COUNT_MODES))
        super().__init__([collision_key, deviation_key], list(count_keys), dtype=torch.int64)
        if count == "step":
            self.out_keys = []  # no running counts to write
        self.alpha = alpha
        self.collision_penalty = collision_penalty
        self.deviation_penalty = deviation_penalty
        self.count = count
        self.reward_key = reward_key

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        return super()._reset(tensordict, tensordict_reset) if self.count == "cumulative" else tensordict_reset

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        return super().transform_observation_spec(observation_spec) if self.count == "cumulative" else observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        return super().transform_input_spec(input_spec) if self.count == "cumulative" else input_spec

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        if self.count == "cumulative":
            next_tensordict = super()._step(tensordict, next_tensordict)
        reward = next_tensordict.get(self.reward_key)
        event_keys = self.out_keys if self.count == "cumulative" else self.in_keys
        n_col, n_dev = (next_tensordict.get(key).to(reward.dtype).reshape(reward.shape) for key in event_keys)
        penalty = self.collision_penalty * n_col + self.deviation_penalty * n_dev
        next_tensordict.set(self.reward_key, (1.0 - self.alpha) * reward - self.alpha * penalty)
        return next_tensordict

"""The per-step safety cost of constrained RL: ``cost = collision + deviation_weight * deviation``."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from transforms._reset import reset_entry
from transforms.args import NON_NEGATIVE, check

__all__ = ["SafetyCost"]


class SafetyCost(Transform):
    """Writes the per-step safety cost ``collision + deviation_weight * deviation`` as a float entry.

    The cost is what a PPO-Lagrangian agent constrains: summed over an episode it gives ``J_c``.
    The default ``deviation_weight`` of ``0.0`` makes the cost the collision flag alone, so that
    with highway-v0's crash termination ``J_c`` is the episode's crash indicator and a cost limit
    ``d = 0.1`` reads "at most 10% of episodes crash". A positive weight also charges each step
    the ego spends deviating (off the road or away from its lane centre, as the env defines it).

    The cost is registered in the observation spec, not the reward spec (an extra reward key
    would make ``env.reward_key`` ambiguous), shaped and placed like the ``collision`` entry.
    In an env, ``_step`` writes it into ``"next"`` and a reset sets it to zero where the
    ``"_reset"`` mask is ``True`` (elsewhere it keeps the last value). Called on stored data
    (``transform(rollout)``), it fills the cost at the root and in ``"next"``, wherever both
    flags are present.

    Args:
        deviation_weight: the cost of one step of deviation, relative to a collision's ``1``.
            Must be finite and non-negative. Defaults to ``0.0``.

    Keyword Args:
        collision_key: the boolean collision entry. Defaults to ``"collision"``.
        deviation_key: the boolean deviation entry. Defaults to ``"deviation"``.
        out_key: where to write the cost. Defaults to ``"cost"``.
        reset_key: the partial-reset mask. Defaults to ``"_reset"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> cost = SafetyCost(deviation_weight=0.5)
        >>> step = TensorDict(
        ...     {
        ...         "collision": torch.tensor([[True], [False], [False]]),
        ...         "deviation": torch.tensor([[True], [True], [False]]),
        ...     },
        ...     [3],
        ... )
        >>> cost._step(TensorDict({}, [3]), step)["cost"].squeeze(-1).tolist()
        [1.5, 0.5, 0.0]
        >>> cost(TensorDict({"next": step}, [3]))["next", "cost"].squeeze(-1).tolist()
        [1.5, 0.5, 0.0]
    """

    invertible = False

    def __init__(
        self,
        deviation_weight: float = 0.0,
        *,
        collision_key: NestedKey = "collision",
        deviation_key: NestedKey = "deviation",
        out_key: NestedKey = "cost",
        reset_key: NestedKey = "_reset",
    ) -> None:
        weight = float(check("deviation_weight", deviation_weight, NON_NEGATIVE))
        super().__init__(in_keys=[collision_key, deviation_key], out_keys=[out_key])
        self.deviation_weight = weight
        self.reset_key = reset_key

    def _cost(self, tensordict: TensorDictBase) -> torch.Tensor:
        collision_key, deviation_key = self.in_keys
        collision = tensordict.get(collision_key).to(torch.float32)
        deviation = tensordict.get(deviation_key).to(torch.float32).reshape(collision.shape)
        return collision + self.deviation_weight * deviation

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], self._cost(next_tensordict))
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        zeros = torch.zeros(self.parent.full_observation_spec[self.in_keys[0]].shape, dtype=torch.float32)
        return reset_entry(tensordict, tensordict_reset, self.out_keys[0], zeros, self.reset_key)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        collision_spec = observation_spec[self.in_keys[0]]
        observation_spec[self.out_keys[0]] = Unbounded(
            shape=collision_spec.shape, dtype=torch.float32, device=collision_spec.device
        )
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        for node in (tensordict, tensordict.get("next", None)):
            if node is not None and all(key in node.keys(include_nested=True) for key in self.in_keys):
                node.set(self.out_keys[0], self._cost(node))
        return tensordict

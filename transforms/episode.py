"""Per-episode bookkeeping transforms: running sums of any entry, and a copy of the raw reward."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["EpisodeSum", "KeepReward"]


def _as_key_list(keys: NestedKey | Sequence[NestedKey]) -> list[NestedKey]:
    if isinstance(keys, (str, tuple)):
        return [keys]
    return list(keys)


class EpisodeSum(Transform):
    """Sums entries of the ``"next"`` tensordict over each episode.

    Unlike :class:`~torchrl.envs.transforms.RewardSum`, the summed entries can be any
    step entry: a boolean event flag such as ``"collision"`` (giving an event count),
    or an auxiliary float such as an unshaped reward kept in the observations.

    The running sums are kept as tensordict entries, one per ``in_key``, shaped like
    the env's ``done`` entry, and registered in both the observation spec and the
    state spec (as :class:`~torchrl.envs.transforms.StepCounter` does), so they
    travel through batched envs, collectors and partial resets. A reset zeroes
    them only where the ``"_reset"`` mask is ``True``.

    Args:
        in_keys: the step entries to sum.
        out_keys: where to write the sums. Defaults to ``"episode_<in_key>"``.

    Keyword Args:
        dtype: dtype of the sums. Use ``torch.int64`` to count boolean events.
            Defaults to ``torch.float32``.
        done_key: the done entry whose shape the sums take. Defaults to ``"done"``.
        reset_key: the partial-reset mask. Defaults to ``"_reset"``.

    Examples:
        Outside an env, the transform can be driven by hand on bare tensordicts:

        >>> import torch
        >>> from tensordict import TensorDict
        >>> counter = EpisodeSum(["collision"], dtype=torch.int64)
        >>> state = counter._reset(
        ...     TensorDict({}, [2]), TensorDict({"done": torch.zeros(2, 1, dtype=torch.bool)}, [2])
        ... )
        >>> step = TensorDict({"collision": torch.tensor([[True], [False]])}, [2])
        >>> counter._step(state, step)["episode_collision"].squeeze(-1).tolist()
        [1, 0]
    """

    invertible = False

    def __init__(
        self,
        in_keys: NestedKey | Sequence[NestedKey],
        out_keys: NestedKey | Sequence[NestedKey] | None = None,
        *,
        dtype: torch.dtype = torch.float32,
        done_key: NestedKey = "done",
        reset_key: NestedKey = "_reset",
    ) -> None:
        in_keys = _as_key_list(in_keys)
        if out_keys is None:
            out_keys = [f"episode_{key if isinstance(key, str) else key[-1]}" for key in in_keys]
        out_keys = _as_key_list(out_keys)
        if len(out_keys) != len(in_keys):
            raise ValueError(f"{type(self).__name__} needs one out_key per in_key, got {in_keys} and {out_keys}.")
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.dtype = dtype
        self.done_key = done_key
        self.reset_key = reset_key

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        reset = tensordict.get(self.reset_key, None)
        zeros = torch.zeros_like(tensordict_reset.get(self.done_key), dtype=self.dtype)
        for out_key in self.out_keys:
            previous = tensordict.get(out_key, None)
            if previous is None or reset is None:
                tensordict_reset.set(out_key, zeros.clone())
            else:
                keep = ~expand_as_right(reset.reshape(previous.shape[: reset.ndim]), previous)
                tensordict_reset.set(out_key, torch.where(keep, previous, zeros))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            value = next_tensordict.get(in_key).to(self.dtype)
            next_tensordict.set(out_key, tensordict.get(out_key) + value.reshape(tensordict.get(out_key).shape))
        return next_tensordict

    def _sum_specs(self) -> Composite:
        done_spec = self.parent.full_done_spec[self.done_key]
        return Composite(
            {key: Unbounded(shape=done_spec.shape, dtype=self.dtype, device=done_spec.device) for key in self.out_keys},
            shape=self.parent.batch_size,
            device=done_spec.device,
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec.update(self._sum_specs())
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        if input_spec["full_state_spec"] is None:
            input_spec["full_state_spec"] = Composite(shape=input_spec.shape, device=input_spec.device)
        input_spec["full_state_spec"].update(self._sum_specs())
        return input_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError(
            f"{type(self).__name__} keeps per-episode state: use it inside an env (step and reset), not on stored data."
        )


class KeepReward(Transform):
    """Copies the env's reward into an observation entry before any shaping.

    Put it right after the base env: transforms further down the chain may rewrite
    ``"reward"``, and the copy keeps what the environment itself paid. The copy is
    registered in the observation spec (not the reward spec, so that
    ``env.reward_key`` stays unique) and is zero after a reset.

    Args:
        in_key: the reward entry. Defaults to ``"reward"``.
        out_key: where to copy it. Defaults to ``"env_reward"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> keep = KeepReward()
        >>> step = keep._step(TensorDict({}, []), TensorDict({"reward": torch.tensor([0.75])}, []))
        >>> step["env_reward"].tolist()
        [0.75]
    """

    invertible = False

    def __init__(self, in_key: NestedKey = "reward", out_key: NestedKey = "env_reward") -> None:
        super().__init__(in_keys=[in_key], out_keys=[out_key])

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        spec = self.parent.full_reward_spec[self.in_keys[0]]
        tensordict_reset.set(self.out_keys[0], spec.zero())
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict.set(self.out_keys[0], next_tensordict.get(self.in_keys[0]).clone())
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec[self.out_keys[0]] = self.parent.full_reward_spec[self.in_keys[0]].clone()
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict.set(self.out_keys[0], tensordict.get(self.in_keys[0]).clone())
        return tensordict

"""A per-step entry through a (partial) reset: zero where the ``_reset`` mask is set, kept elsewhere."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right

__all__ = ["reset_entry"]


def reset_entry(
    tensordict: TensorDictBase | None,
    tensordict_reset: TensorDictBase,
    key: NestedKey,
    zeros: torch.Tensor,
    reset_key: NestedKey = "_reset",
) -> TensorDictBase:
    """Sets ``key`` in ``tensordict_reset``: ``zeros`` for the envs that ``reset_key`` resets (all of them without
    a mask or a previous value), the previous value of ``tensordict`` for the others.

    Examples:
        >>> from tensordict import TensorDict
        >>> before = TensorDict({"c": torch.ones(3, 1), "_reset": torch.tensor([[False], [True], [False]])}, [3])
        >>> reset_entry(before, TensorDict({}, [3]), "c", torch.zeros(3, 1))["c"].squeeze(-1).tolist()
        [1.0, 0.0, 1.0]
    """
    previous = tensordict.get(key, None) if tensordict is not None else None
    reset = tensordict.get(reset_key, None) if tensordict is not None else None
    if previous is None or reset is None:
        return tensordict_reset.set(key, zeros)
    keep = ~expand_as_right(reset.reshape(previous.shape[: reset.ndim]), previous)
    return tensordict_reset.set(key, torch.where(keep, previous, zeros))

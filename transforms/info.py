"""Reading scalar ``info`` values (plain Python bools and floats) into tensordict entries."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs.gym_like import BaseInfoDictReader

__all__ = ["ScalarInfoReader"]


class ScalarInfoReader(BaseInfoDictReader):
    """Reads scalar entries of a single env's ``info`` dict into ``(1,)``-shaped entries.

    TorchRL's ``default_info_dict_reader`` expects numpy values with a ``dtype``;
    many envs (highway-env among them) put plain Python ``bool`` and ``float`` in
    ``info``. This reader converts each listed key with an explicit dtype and
    registers a spec for it: boolean keys get a two-valued ``Categorical`` spec,
    the others an ``Unbounded`` one. A key missing from ``info`` is written as zero.

    Args:
        dtypes: a mapping from info key to the dtype of its entry.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> reader = ScalarInfoReader({"crashed": torch.bool, "speed": torch.float32})
        >>> td = reader({"crashed": True, "speed": 25.0}, TensorDict({}, []))
        >>> td["crashed"], td["speed"]
        (tensor([True]), tensor([25.]))
        >>> reader.info_spec["crashed"].dtype
        torch.bool
    """

    def __init__(self, dtypes: Mapping[str, torch.dtype]) -> None:
        self.dtypes = dict(dtypes)
        self._info_spec = Composite(
            {key: self._spec_for(dtype) for key, dtype in self.dtypes.items()},
            shape=(),
        )

    @staticmethod
    def _spec_for(dtype: torch.dtype) -> TensorSpec:
        if dtype is torch.bool:
            return Categorical(2, shape=(1,), dtype=torch.bool)
        return Unbounded(shape=(1,), dtype=dtype)

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        for key, dtype in self.dtypes.items():
            value = info_dict.get(key, 0)
            tensordict.set(key, torch.tensor([value], dtype=dtype, device=tensordict.device))
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return self._info_spec

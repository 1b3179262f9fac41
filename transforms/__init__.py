"""Reusable TorchRL transforms for safety-constrained RL.

This package depends on torch, tensordict and torchrl only; it knows nothing of any
particular environment. The safety transforms read boolean ``collision`` and
``deviation`` entries (names configurable) that the env or an info reader provides.

The transforms load on first use (``transforms.RewardBlend``), so that ``transforms.args``, the value rules that
safedrive's config checks share, imports no torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_MODULES = {
    "ActionShield": "transforms.shield",
    "EpisodeSum": "transforms.episode",
    "KeepReward": "transforms.episode",
    "LaneChangeReward": "transforms.lane_change",
    "RewardBlend": "transforms.reward_blend",
    "SafetyCost": "transforms.cost",
    "SafetyTerminate": "transforms.safety_terminate",
    "ScalarInfoReader": "transforms.info",
}
__all__ = sorted(_MODULES)


def __getattr__(name: str) -> Any:
    if name not in _MODULES:
        raise AttributeError(f"module 'transforms' has no attribute {name!r}")
    return getattr(importlib.import_module(_MODULES[name]), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])

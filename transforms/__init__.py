"""Reusable TorchRL transforms for safety-constrained RL.

This package depends on torch, tensordict and torchrl only; it knows nothing of any
particular environment. The safety transforms read boolean ``collision`` and
``deviation`` entries (names configurable) that the env or an info reader provides.
"""

from transforms.cost import SafetyCost
from transforms.episode import EpisodeSum, KeepReward
from transforms.info import ScalarInfoReader
from transforms.reward_blend import RewardBlend
from transforms.safety_terminate import SafetyTerminate
from transforms.shield import ActionShield

__all__ = [
    "ActionShield",
    "EpisodeSum",
    "KeepReward",
    "RewardBlend",
    "SafetyCost",
    "SafetyTerminate",
    "ScalarInfoReader",
]

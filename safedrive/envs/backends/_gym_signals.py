"""The gym backend's safety signals: highway-env's ego vehicle read into the entries of each step."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from safedrive.envs.highway import DEVIATION_MODES
from transforms import ScalarInfoReader

SIGNAL_DTYPES = {
    "collision": torch.bool,
    "deviation": torch.bool,
    "speed": torch.float32,
    "lateral_offset": torch.float32,
}


class HighwaySafetyReader(ScalarInfoReader):
    """Reads highway-env's ego vehicle into the safety entries of each step.

    ``collision`` is the ego's ``crashed`` flag. ``deviation`` is, with
    ``mode="road"``, the ego being off the road; with ``mode="lateral"``, the
    ego's distance from its lane's centre line exceeding ``max_lateral_offset``
    metres.

    Args:
        gym_env: the gymnasium highway-env env (wrappers allowed).
        mode: ``"road"`` or ``"lateral"``.
        max_lateral_offset: the ``"lateral"`` threshold, in metres.
    """

    def __init__(self, gym_env: Any, mode: str = "road", max_lateral_offset: float = 1.0) -> None:
        if mode not in DEVIATION_MODES:
            raise ValueError(f"deviation={mode!r} is not one of {DEVIATION_MODES}.")
        super().__init__(SIGNAL_DTYPES)
        self.gym_env = gym_env
        self.mode = mode
        self.max_lateral_offset = max_lateral_offset

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        ego = self.gym_env.unwrapped.vehicle
        offset = float(ego.lane.local_coordinates(ego.position)[1])
        deviation = not ego.on_road if self.mode == "road" else abs(offset) > self.max_lateral_offset
        signals = {"collision": bool(ego.crashed), "deviation": deviation, "speed": float(ego.speed)}
        return super().__call__({**signals, "lateral_offset": offset}, tensordict)

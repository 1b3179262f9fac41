"""The learning rate over a run (``ppo.lr_schedule``): constant, or annealed from ``ppo.lr`` to ``ppo.lr_final``.

The rate of a batch is a function of the frames collected before it, so a resumed run continues the schedule
where it stopped with nothing of its own to save.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class LearningRate:
    """The rate for the batch collected after ``frames`` frames of a run of ``total`` frames.

    ``linear`` falls by the same step each batch (CleanRL's ``anneal_lr`` when ``final`` is 0); ``cosine`` follows
    half a cosine, ``final + (start - final) * (1 + cos(pi * progress)) / 2``. The first batch trains at ``start``.

    Examples:
        >>> rate = LearningRate(start=1e-3, final=0.0, schedule="linear", total=4000)
        >>> [round(rate(frames), 6) for frames in (0, 1000, 2000, 3000)]
        [0.001, 0.00075, 0.0005, 0.00025]
        >>> round(LearningRate(1e-3, 1e-4, "cosine", 4000)(2000), 6)
        0.00055
        >>> LearningRate(1e-3, 0.0, "constant", 4000)(3000)
        0.001
    """

    start: float
    final: float
    schedule: str
    total: int

    @classmethod
    def of(cls, ppo: Any) -> LearningRate:
        """The ``ppo`` config group's schedule, over ``ppo.lr_frames`` (null: the run's planned frames). A run of
        fewer frames than that stops partway along the schedule, as a longer run's snapshot at its frames would."""
        frames = ppo.planned_frames if ppo.lr_frames is None else ppo.lr_frames
        return cls(float(ppo.lr), float(ppo.lr_final), str(ppo.lr_schedule), int(frames))

    def __call__(self, frames: int) -> float:
        progress = min(max(frames / self.total, 0.0), 1.0)
        if self.schedule == "linear":
            return self.start + (self.final - self.start) * progress
        if self.schedule == "cosine":
            return self.final + (self.start - self.final) * (1.0 + math.cos(math.pi * progress)) / 2.0
        return self.start

    def apply(self, optimizer: torch.optim.Optimizer, frames: int) -> None:
        """Sets every parameter group of ``optimizer`` to the rate for the batch after ``frames`` frames."""
        rate = self(frames)
        for group in optimizer.param_groups:
            group["lr"] = rate

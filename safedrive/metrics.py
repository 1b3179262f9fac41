"""Per-iteration statistics of a collected batch, under the same names for every variant."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

# ClipPPOLoss's outputs, as logged.
LOSS_METRICS = {
    "loss_objective": "loss/objective",
    "loss_critic": "loss/critic",
    "loss_entropy": "loss/entropy",
    "entropy": "loss/policy_entropy",
    "kl_approx": "loss/kl_approx",
    "clip_fraction": "loss/clip_fraction",
}
EPISODE_METRICS = {
    "train/episode_return": "episode_reward",
    "train/env_return": "episode_env_reward",
    "train/episode_length": "step_count",
    "train/collisions_per_episode": "episode_collision",
    "train/deviations_per_episode": "episode_deviation",
}


def batch_metrics(data: TensorDictBase) -> dict[str, float]:
    """Step means over the batch; episode means over the episodes that ended in it (none: left out)."""
    step = data["next"]
    done = step["done"].squeeze(-1)
    stats = {
        "train/reward": step["reward"].mean(),
        "train/env_reward": step["env_reward"].mean(),
        "train/speed": step["speed"].mean(),
        "train/episodes": done.sum().to(torch.float32),
    }
    if done.any():
        for name, key in EPISODE_METRICS.items():
            stats[name] = step[key][done].to(torch.float32).mean()
    return {name: float(value) for name, value in stats.items()}

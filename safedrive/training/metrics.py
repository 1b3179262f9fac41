"""Per-iteration statistics of a collected batch, under the same names for every variant."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

from safedrive.common.metric_names import EPISODE_METRICS


def batch_metrics(data: TensorDictBase) -> dict[str, float]:
    """Step means over the batch (with a shield: ``train/shielded``, the share of steps it replaced the
    action); episode means over the episodes that ended in it (none: left out), and their collisions per 100 km
    (all their collisions over all their distance, as the evaluation counts them)."""
    step = data["next"]
    done = step["done"].squeeze(-1)
    stats = {
        "train/reward": step["reward"].mean(),
        "train/env_reward": step["env_reward"].mean(),
        "train/speed": step["speed"].mean(),
        "train/episodes": done.sum().to(torch.float32),
    }
    shielded = step.get("shielded", None)  # a shield's interventions (transforms.ActionShield)
    if shielded is not None:
        stats["train/shielded"] = shielded.to(torch.float32).mean()
    if done.any():
        for name, key in EPISODE_METRICS.items():
            stats[name] = step[key][done].to(torch.float32).mean()
        distance = step["episode_speed"][done].sum()  # metres: one policy step per second
        collisions = step["episode_collision"][done].sum().to(torch.float32)
        stats["train/collisions_per_100km"] = collisions / distance.clamp_min(1e-6) * 1e5
    return {name: float(value) for name, value in stats.items()}

"""The highway environment as a TorchRL env: safety signals, flat observations, episode statistics.

Every backend yields the same entries, which the safety transforms and the training loop read:

- ``observation``: the Kinematics observation flattened to ``vehicles_count * len(features)`` values;
- ``collision``, ``deviation``: boolean safety events of this step;
- ``speed`` (m/s) and ``lateral_offset`` (m from the centre of the ego's lane);
- ``env_reward``: the env's own reward, kept before any shaping;
- ``episode_env_reward``, ``episode_speed`` (the sum of the speeds: the distance driven, in metres at
  one policy step per second), ``episode_collision``, ``episode_deviation``, ``episode_reward`` and
  ``step_count``: running per-episode statistics, read at ``done`` for the logs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import Compose, EnvBase, RewardSum, StepCounter, Transform, TransformedEnv

from safedrive.envs.highway import lane_change_term
from transforms import EpisodeSum, KeepReward, LaneChangeReward


def make_env(
    env_cfg: Mapping[str, Any],
    backend: Any,
    transforms: Sequence[Transform] = (),
    seed: int | None = None,
    render_mode: str | None = None,
) -> EnvBase:
    """Builds the highway env with the safety signals, the variant's transforms and the episode statistics.

    Args:
        env_cfg: the ``env`` config group (``id``, ``config``, ``deviation``, ``max_lateral_offset``).
        backend: the backend object (:mod:`safedrive.envs.backend`) that makes the base env.
        transforms: the variant's transforms (:func:`safedrive.config.variants.build_transforms`), in chain order.
        seed: seeds the env now (``None``: leave it to the caller or the collector).
        render_mode: highway-env's ``render_mode`` (``"rgb_array"`` renders offscreen); gym backend only.
    """
    env_cfg = {**env_cfg, "config": _plain(env_cfg["config"])}
    base, head = backend.make_base(env_cfg, render_mode)
    env = TransformedEnv(
        base,
        Compose(
            *head,
            KeepReward(out_key="env_reward"),
            EpisodeSum(["env_reward", "speed"]),
            EpisodeSum(["collision", "deviation"], dtype=torch.int64),
            *_lane_change_charge(env_cfg),
            *(transform.clone() for transform in transforms),  # each env its own copy
            RewardSum(),
            StepCounter(),
        ),
    )
    if seed is not None:
        env.set_seed(seed)
    return env


def _lane_change_charge(env_cfg: Mapping[str, Any]) -> list[Transform]:
    """With ``env.charge_lane_changes``, Table 1's ``lane_change_reward`` on each lane-change action, on the env's
    reward scale; after ``env_reward`` is kept, so the env return that evaluations report is highway-env's own."""
    if not env_cfg.get("charge_lane_changes", False):
        return []
    return [LaneChangeReward(lane_change_term(env_cfg["config"]))]


def _plain(value: Any) -> Any:
    """Plain dicts and lists for highway-env, which rejects OmegaConf containers."""
    if isinstance(value, DictConfig):
        return OmegaConf.to_container(value, resolve=True)
    return dict(value)

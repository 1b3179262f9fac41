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

from collections.abc import Mapping
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.envs import (
    Compose,
    EnvBase,
    FlattenObservation,
    GymEnv,
    RewardSum,
    StepCounter,
    Transform,
    TransformedEnv,
)

from safedrive.envpool_backend import EnvPoolHighwayEnv
from transforms import EpisodeSum, KeepReward, RewardBlend, SafetyTerminate, ScalarInfoReader

DEVIATION_MODES = ("road", "lateral")
BACKENDS = ("gym", "envpool")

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


def variant_transforms(variant: Mapping[str, Any]) -> list[Transform]:
    """The safety transforms a variant config asks for, in chain order."""
    chain: list[Transform] = []
    if variant.get("reward_blend"):
        chain.append(RewardBlend(**variant["reward_blend"]))
    if variant.get("safety_terminate"):
        chain.append(SafetyTerminate(**variant["safety_terminate"]))
    return chain


def make_env(
    env_cfg: Mapping[str, Any],
    backend: Mapping[str, Any],
    variant: Mapping[str, Any],
    seed: int | None = None,
    render_mode: str | None = None,
) -> EnvBase:
    """Builds the highway env with the safety signals, the variant's transforms and the episode statistics.

    Args:
        env_cfg: the ``env`` config group (``id``, ``config``, ``deviation``, ``max_lateral_offset``).
        backend: the ``backend`` config group: ``name`` ``gym`` (one highway-env env) or ``envpool``
            (``num_envs`` C++ envs stepped by ``num_threads`` threads).
        variant: the ``variant`` config group (``reward_blend`` and/or ``safety_terminate``, or neither).
        seed: seeds the env now (``None``: leave it to the caller or the collector).
        render_mode: highway-env's ``render_mode`` (``"rgb_array"`` renders offscreen); gym backend only.
    """
    if backend["name"] == "envpool":
        if render_mode is not None:
            raise ValueError("the envpool backend does not render; use the gym backend for videos")
        base: EnvBase = EnvPoolHighwayEnv(
            env_cfg["id"],
            _plain(env_cfg["config"]),
            num_envs=backend["num_envs"],
            num_threads=backend["num_threads"],
            deviation=env_cfg["deviation"],
            max_lateral_offset=env_cfg["max_lateral_offset"],
        )
        head: list[Transform] = []
    else:
        import highway_env  # noqa: F401  (registers the scenarios, also inside spawned workers)

        base = GymEnv(
            env_cfg["id"], config=_plain(env_cfg["config"]), categorical_action_encoding=True, render_mode=render_mode
        )
        reader = HighwaySafetyReader(base._env, env_cfg["deviation"], env_cfg["max_lateral_offset"])
        base.set_info_dict_reader(reader)
        head = [FlattenObservation(-2, -1, in_keys=["observation"])]
    env = TransformedEnv(
        base,
        Compose(
            *head,
            KeepReward(out_key="env_reward"),
            EpisodeSum(["env_reward", "speed"]),
            EpisodeSum(["collision", "deviation"], dtype=torch.int64),
            *variant_transforms(variant),
            RewardSum(),
            StepCounter(),
        ),
    )
    if seed is not None:
        env.set_seed(seed)
    return env


def _plain(value: Any) -> Any:
    """Plain dicts and lists for highway-env, which rejects OmegaConf containers."""
    if isinstance(value, DictConfig):
        return OmegaConf.to_container(value, resolve=True)
    return dict(value)

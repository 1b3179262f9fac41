"""What EnvPool's highway takes: a highway-env ``config`` mapped onto EnvPool's keywords, and checked.

Kept apart from the env itself so that checking a config imports neither EnvPool nor TorchRL.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from safedrive.common.errors import ConfigError
from safedrive.envs.highway import FEATURES

SCENARIOS = {"highway-v0": "highway-v0", "highway-fast-v0": "highway-fast-v0"}

# highway-env config key -> EnvPool keyword (same meaning, same units)
SAME_KEYS = {
    "lanes_count": "lanes_count",
    "vehicles_count": "vehicles_count",
    "vehicles_density": "vehicles_density",
    "duration": "duration",
    "collision_reward": "collision_reward",
    "right_lane_reward": "right_lane_reward",
    "high_speed_reward": "high_speed_reward",
    "lane_change_reward": "lane_change_reward",
    "offroad_terminal": "offroad_terminal",
    "normalize_reward": "normalize_reward",
    "simulation_frequency": "simulation_frequency",
    "policy_frequency": "policy_frequency",
    "ego_spacing": "ego_spacing",
    "initial_lane_id": "initial_lane_id",
}
SUPPORTED = sorted([*SAME_KEYS, "reward_speed_range", "observation", "action"])


def envpool_kwargs(scenario: str, config: Mapping[str, Any]) -> dict[str, Any]:
    """Maps a highway-env ``config`` onto EnvPool's keywords; any key it cannot honour is an error."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"env.id={scenario!r} is not available with backend=envpool; allowed: {', '.join(SCENARIOS)}")
    kwargs: dict[str, Any] = {}
    for key, value in config.items():
        if key in SAME_KEYS:
            kwargs[SAME_KEYS[key]] = -1 if key == "initial_lane_id" and value is None else value
        elif key == "reward_speed_range":
            kwargs["reward_speed_low"], kwargs["reward_speed_high"] = (float(v) for v in value)
        elif key == "observation":
            _check_observation(value)
            kwargs["observation_vehicles_count"] = value.get("vehicles_count", 5)
        elif key == "action":
            if value.get("type") != "DiscreteMetaAction" or set(value) - {"type"}:
                raise ConfigError(
                    f"env.config.action={dict(value)} is not supported by backend=envpool; "
                    "allowed: {type: DiscreteMetaAction}"
                )
        else:
            raise ConfigError(
                f"env.config.{key} is not supported by backend=envpool; supported: {', '.join(SUPPORTED)}"
            )
    if "duration" in kwargs:
        kwargs["max_episode_steps"] = int(kwargs["duration"])
    return kwargs


def _check_observation(observation: Mapping[str, Any]) -> None:
    allowed = {"type": "Kinematics", "features": list(FEATURES)}
    for key, value in observation.items():
        if key == "vehicles_count":
            continue
        if key not in allowed or (list(value) if key == "features" else value) != allowed[key]:
            raise ConfigError(
                f"env.config.observation.{key}={value} is not supported by backend=envpool; "
                f"allowed: vehicles_count, type: Kinematics, features: [{', '.join(FEATURES)}]"
            )

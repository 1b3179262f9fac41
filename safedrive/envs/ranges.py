"""Physical ranges of the highway-env ``env.config`` keys that safedrive passes on, on either backend, for every
road (``highway-v0``, ``highway-fast-v0``, ``merge-v0``, ``roundabout-v0``, ``intersection-v0``).

One table, checked before any env is built: EnvPool's C++ highway crashes the process on some values
(``observation.vehicles_count=0``), and both simulators hang or fail late on others. A key means the same on every
road that reads it; which keys a road reads is the backend's check (``env.config.<key>`` must be a key of the road's
config).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from safedrive.common.rules import require
from transforms.args import Check, Number, OneOf, Optional, is_number

BOOL = OneOf((True, False))
FINITE = Number()
HIGHWAY_RANGES = {
    "lanes_count": Number(1, 10, integer=True),
    "vehicles_count": Number(0, 200, integer=True),
    "vehicles_density": Number(0, 10, low_open=True),
    "duration": Number(1, 10_000, integer=True),
    "collision_reward": FINITE,
    "right_lane_reward": FINITE,
    "high_speed_reward": FINITE,
    "lane_change_reward": FINITE,
    "reward_speed_range": Check(
        lambda v: len(v) == 2 and all(is_number(x) for x in v) and v[0] < v[1],
        "two finite numbers [low, high], low < high",
    ),
    "offroad_terminal": BOOL,
    "normalize_reward": BOOL,
    "simulation_frequency": Number(1, 1000, integer=True),
    "policy_frequency": Number(1, 1000, integer=True),
    "ego_spacing": Number(0, 100, low_open=True),
    "initial_lane_id": Optional(Number(0, 9, integer=True)),
    # merge-v0
    "merging_speed_reward": FINITE,
    # roundabout-v0
    "incoming_vehicle_destination": Optional(Number(0, 3, integer=True)),
    # intersection-v0
    "arrived_reward": FINITE,
    "spawn_probability": Number(0, 1),
    "initial_vehicle_count": Number(0, 50, integer=True),
    "destination": Optional(OneOf(("o0", "o1", "o2", "o3"))),
    "controlled_vehicles": Check(lambda v: v == 1, "1 (safedrive drives one vehicle)"),
}
OBSERVATION_RANGES = {"vehicles_count": Number(1, 100, integer=True)}


def check_highway_config(config: Mapping[str, Any]) -> None:
    """Each key of ``env.config`` that has a range; keys without one are the backend's to accept or refuse."""
    for key, rule in HIGHWAY_RANGES.items():
        if key in config:
            require(rule.allows(config[key]), f"env.config.{key}", config[key], rule.describe())
    observation = config.get("observation") or {}
    for key, rule in OBSERVATION_RANGES.items():
        if key in observation:
            value = observation[key]
            require(rule.allows(value), f"env.config.observation.{key}", value, rule.describe())
    simulation, policy = config.get("simulation_frequency", 15), config.get("policy_frequency", 1)
    require(
        simulation % policy == 0,
        "env.config.policy_frequency",
        policy,
        f"a divisor of env.config.simulation_frequency={simulation} (whole simulation steps per policy step)",
    )
    lane = config.get("initial_lane_id")
    lanes = config.get("lanes_count", 4)
    require(lane is None or lane < lanes, "env.config.initial_lane_id", lane, f"< env.config.lanes_count={lanes}")

"""highway-env facts that safedrive reads in many places, in one module with no torch, so that checking a config
and reading results import nothing heavy.

The safety signals every backend yields are ``collision`` and ``deviation`` (boolean, per step), ``speed``
(m/s) and ``lateral_offset`` (m from the centre of the ego's lane). What counts as a deviation is
``env.deviation``: ``road``, the ego leaves the road; ``lateral``, the ego is more than
``env.max_lateral_offset`` metres from its lane's centre line.

>>> ACTION_NAMES[META_ACTIONS["slower"]]
'SLOWER'
>>> feature_half_ranges(3)
(1.0, 200.0, 12.0, 80.0, 80.0, 1.0, 1.0)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import torch

DEVIATION_MODES = ("road", "lateral")

# The roads whose geometry the reference rule, the TTC shield, the teacher and crash attribution assume: a straight
# road of parallel lanes along x, the ego's observation relative to it. Elsewhere they are refused, or say unknown.
STRAIGHT_ROADS = ("highway-v0", "highway-fast-v0")
# The roads whose episode ends when the ego reaches its destination: an ended episode with no crash has arrived.
ARRIVING_ROADS = ("intersection-v0",)
# intersection-v0's exits from the ego's approach (o0): a left turn, straight on, a right turn
CROSSING_EXITS = ("o1", "o2", "o3")

# The Kinematics features safedrive observes, per vehicle, on every backend.
FEATURES = ("presence", "x", "y", "vx", "vy", "cos_h", "sin_h")
# highway_env.envs.common.action.DiscreteMetaAction.ACTIONS_ALL, in index order
ACTION_NAMES = ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
N_ACTIONS = len(ACTION_NAMES)
# The command-line names of the meta-actions (``evaluate --constant slower``): lower case, no ``LANE_``.
META_ACTIONS = {name.lower().removeprefix("lane_"): index for index, name in enumerate(ACTION_NAMES)}

# highway_env DiscreteMetaAction.ACTIONS_LONGI and ACTIONS_LAT: the actions of a longitudinal-only (lateral: false)
# or lateral-only (longitudinal: false) meta-action space, in index order
LONGITUDINAL_NAMES = ("SLOWER", "IDLE", "FASTER")
LATERAL_NAMES = ("LANE_LEFT", "IDLE", "LANE_RIGHT")


def action_names(action: dict | None) -> tuple[str, ...]:
    """The meta-actions of an ``env.config.action`` node, in index order.

    >>> action_names({"type": "DiscreteMetaAction", "longitudinal": True, "lateral": False})
    ('SLOWER', 'IDLE', 'FASTER')
    >>> len(action_names(None))
    5
    """
    action = action or {}
    longitudinal, lateral = action.get("longitudinal", True), action.get("lateral", True)
    if longitudinal and not lateral:
        return LONGITUDINAL_NAMES
    if lateral and not longitudinal:
        return LATERAL_NAMES
    return ACTION_NAMES


MAX_SPEED = 40.0  # highway_env Vehicle.MAX_SPEED, m/s
LANE_WIDTH = 4.0  # highway_env AbstractLane.DEFAULT_WIDTH, m
VEHICLE_LENGTH = 5.0  # highway_env Vehicle.LENGTH, m
VEHICLE_WIDTH = 2.0  # highway_env Vehicle.WIDTH, m


def feature_half_ranges(lanes_count: int) -> tuple[float, ...]:
    """The half-ranges by which highway-env's ``KinematicObservation`` normalises each feature onto [-1, 1]
    (``normalize=True``, no ``features_range``): presence and heading are not scaled, ``x`` spans
    ``+-5 MAX_SPEED``, ``y`` the road's width ``+-LANE_WIDTH * lanes_count``, the velocities ``+-2 MAX_SPEED``."""
    if lanes_count < 1:
        raise ValueError(f"lanes_count={lanes_count!r} is not allowed; lanes_count must be >= 1")
    return (1.0, 5 * MAX_SPEED, LANE_WIDTH * lanes_count, 2 * MAX_SPEED, 2 * MAX_SPEED, 1.0, 1.0)


def denormalize(observation: Any, lanes_count: int) -> torch.Tensor:
    """Normalised observations ``[..., 7 V]`` (or ``[..., V, 7]``, a tensor, an array or a list) -> ``[..., V, 7]`` in
    metres and m/s, by :func:`feature_half_ranges`. Clipped values stay clipped: a vehicle more than 200 m away reads
    200 m. (torch is imported here, when it is called.)"""
    import torch

    obs = torch.as_tensor(observation, dtype=torch.float32)
    if obs.shape[-1] != len(FEATURES):
        if obs.shape[-1] % len(FEATURES):
            raise ValueError(f"the last dimension ({obs.shape[-1]}) is not a multiple of {len(FEATURES)} features")
        obs = obs.unflatten(-1, (-1, len(FEATURES)))
    return obs * torch.tensor(feature_half_ranges(lanes_count), device=obs.device)


# highway_env HighwayEnv.default_config: the reward keys that a config may leave out
REWARD_DEFAULTS = {
    "collision_reward": -1.0,
    "right_lane_reward": 0.1,
    "high_speed_reward": 0.4,
    "lane_change_reward": 0.0,
    "normalize_reward": True,
}


def lane_change_term(config: dict) -> float:
    """``lane_change_reward`` on the scale of highway-v0's reward: divided by the width of the range that
    ``normalize_reward`` maps onto [0, 1] (``collision_reward`` to ``high_speed_reward + right_lane_reward``), as the
    env would scale the term if its reward summed it.

    >>> lane_change_term({"collision_reward": -3.0, "right_lane_reward": 0.2, "high_speed_reward": 0.8,
    ...                   "lane_change_reward": -0.05})
    -0.0125
    >>> lane_change_term({"lane_change_reward": -0.05, "normalize_reward": False})
    -0.05
    """
    values = {**REWARD_DEFAULTS, **{key: config[key] for key in REWARD_DEFAULTS if key in config}}
    term = float(values["lane_change_reward"])
    if not values["normalize_reward"]:
        return term
    width = values["high_speed_reward"] + values["right_lane_reward"] - values["collision_reward"]
    return term / width

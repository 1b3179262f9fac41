"""Crash attribution and action histograms, from highway-env's normalised Kinematics observations.

The observation (gym and envpool backends alike) is ``V`` vehicles x 7 features
``[presence, x, y, vx, vy, cos_h, sin_h]``, flattened to ``7 V`` values. Row 0 is the ego, in absolute
coordinates; the other rows are relative to the ego (``absolute=False``): ``x, y, vx, vy`` minus the
ego's, while ``cos_h, sin_h`` stay absolute. highway-env's ``KinematicObservation.normalize_obs``
(``normalize=True``, no ``features_range``) maps each feature linearly from a symmetric range onto
``[-1, 1]`` and clips it:

- ``x``: ``+-5 * Vehicle.MAX_SPEED`` = ``+-200`` m;
- ``y``: ``+-AbstractLane.DEFAULT_WIDTH * lanes`` = ``+-4 * lanes_count`` m (the straight road's side lanes);
- ``vx``, ``vy``: ``+-2 * Vehicle.MAX_SPEED`` = ``+-80`` m/s.

On a straight highway ``x`` runs along the road and ``y`` across it (lane ``i``'s centre at ``4 i`` m,
the leftmost lane at ``y = 0``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
import torch

from safedrive.common.metric_names import CRASH_CLASSES
from safedrive.envs.highway import (
    ACTION_NAMES,
    FEATURES,
    LANE_WIDTH,
    VEHICLE_LENGTH,
    VEHICLE_WIDTH,
    denormalize,
)

__all__ = [
    "ACTION_NAMES",
    "CONTACT_GAP",
    "CRASH_CLASSES",
    "FEATURES",
    "action_shares",
    "attribute_crash",
    "attribute_crashes",
    "bumper_gap",
    "crash_shares",
    "denormalize",
]

# The episode ends at the end of the policy step in which the crash happened: for the rest of that step
# (up to 1 s at policy_frequency 1) the crashed vehicles brake, keep their headings or spin, and drift
# apart. Measured on highway-env 1.12 with the Table-1 config (250 crashes, random and IDLE policies), the
# partner's bumper gap at the last observation was under 2.9 m in 90% of crashes and under 3.8 m in 248;
# two partners that spun 8 m away are left "unknown". A vehicle level with the ego in the next lane has a
# gap of 2 m, so this threshold only decides between a partner and no partner, not between candidates.
CONTACT_GAP = 4.0

TensorLike = torch.Tensor | np.ndarray | Sequence[float]


def bumper_gap(dx: torch.Tensor, dy: torch.Tensor) -> torch.Tensor:
    """The distance between two axis-aligned 5 m x 2 m vehicles whose centres are ``(dx, dy)`` metres apart.

    Zero when the boxes touch or overlap; headings (small on a highway) are ignored.
    """
    gap_x = (dx.abs() - VEHICLE_LENGTH).clamp_min(0.0)
    gap_y = (dy.abs() - VEHICLE_WIDTH).clamp_min(0.0)
    return torch.hypot(gap_x, gap_y)


def _partner(vehicles: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For ``[N, V, 7]`` de-normalised rows: the row index (1..V-1) with the smallest bumper gap, and that gap."""
    others = vehicles[:, 1:, :]
    gap = bumper_gap(others[..., 1], others[..., 2])
    gap = torch.where(others[..., 0] > 0.5, gap, torch.full_like(gap, torch.inf))
    if gap.shape[-1] == 0:
        return torch.zeros(len(vehicles), dtype=torch.long), torch.full((len(vehicles),), torch.inf)
    best_gap, best = gap.min(dim=-1)
    return best + 1, best_gap


def attribute_crashes(
    observations: TensorLike,
    lanes_count: int,
    *,
    contact_gap: float = CONTACT_GAP,
    lane_change_fault: bool = False,
) -> list[str]:
    """Who hit whom, for a batch of last observations of episodes that ended in a collision.

    The crash partner is the present vehicle with the smallest bumper gap to the ego (see
    :func:`bumper_gap`); if that gap exceeds ``contact_gap`` metres the crash is ``"unknown"``.
    Otherwise it is ``"ego_into_other"`` when the partner is ahead (``dx > 0``) and in the ego's lane
    (``|dy| < LANE_WIDTH / 2``): the ego drove into it; and ``"other_into_ego"`` when it is behind or
    beside the ego (rear-ended, or cut into from the side).

    Args:
        observations: ``[..., 7 V]`` or ``[..., V, 7]`` normalised observations.
        lanes_count: the road's number of lanes (it sets the ``y`` range).
        contact_gap: the largest bumper gap, in metres, at which a vehicle counts as the partner.
        lane_change_fault: also blame the ego for side contacts in which the ego moves laterally
            towards the partner faster than the partner moves towards it (the ego cut in).

    Returns:
        One of :data:`CRASH_CLASSES` per observation, in row-major order of the batch dimensions.
    """
    vehicles = denormalize(observations, lanes_count)
    vehicles = vehicles.reshape(-1, *vehicles.shape[-2:])
    index, gap = _partner(vehicles)
    other = vehicles[torch.arange(len(vehicles)), index]
    dx, dy = other[:, 1], other[:, 2]
    ego_fault = (dx > 0) & (dy.abs() < LANE_WIDTH / 2)
    if lane_change_fault:
        ego_vy = vehicles[:, 0, 4]
        side = torch.sign(dy)
        ego_towards = ego_vy * side
        other_towards = -(other[:, 4] + ego_vy) * side  # the partner's vy is relative to the ego's
        ego_fault |= ~ego_fault & (dy.abs() >= LANE_WIDTH / 2) & (ego_towards > other_towards)
    labels = np.where(ego_fault.numpy(), CRASH_CLASSES[0], CRASH_CLASSES[1])
    labels = np.where((gap <= contact_gap).numpy(), labels, CRASH_CLASSES[2])
    return [str(label) for label in labels]


def attribute_crash(observation: TensorLike, lanes_count: int, **kwargs: float | bool) -> str:
    """:func:`attribute_crashes` for one observation ``[7 V]`` (or ``[V, 7]``).

    Examples:
        >>> import torch
        >>> obs = torch.zeros(10, 7)
        >>> obs[0, :] = torch.tensor([1.0, 0.5, 4 / 12, 25 / 80, 0.0, 1.0, 0.0])  # ego in the middle lane
        >>> obs[1, :3] = torch.tensor([1.0, 5.5 / 200, 0.0])  # 5.5 m ahead, same lane
        >>> attribute_crash(obs.flatten(), lanes_count=3)
        'ego_into_other'
        >>> obs[1, 1] = -5.5 / 200  # 5.5 m behind
        >>> attribute_crash(obs.flatten(), lanes_count=3)
        'other_into_ego'
    """
    obs = torch.as_tensor(observation, dtype=torch.float32)
    return attribute_crashes(obs.unsqueeze(0), lanes_count, **kwargs)[0]


def crash_shares(labels: Sequence[str]) -> dict[str, float]:
    """The share of each of :data:`CRASH_CLASSES` among ``labels`` (all zeros for no labels)."""
    unknown = sorted(set(labels) - set(CRASH_CLASSES))
    if unknown:
        raise ValueError(f"unknown crash classes {unknown}; allowed: {', '.join(CRASH_CLASSES)}")
    counts = Counter(labels)
    total = max(len(labels), 1)
    return {name: counts[name] / total for name in CRASH_CLASSES}


def action_shares(actions: TensorLike, n_actions: int = len(ACTION_NAMES)) -> list[float]:
    """The share of each action index ``0 .. n_actions - 1`` among ``actions`` (any shape; zeros if empty).

    For highway-env's ``DiscreteMetaAction`` the indices name :data:`ACTION_NAMES`.

    Examples:
        >>> action_shares([1, 1, 4, 0])
        [0.25, 0.5, 0.0, 0.0, 0.25]
    """
    flat = torch.as_tensor(actions).reshape(-1)
    if flat.is_floating_point() and not torch.equal(flat, flat.round()):
        raise ValueError("actions must be integer action indices")
    flat = flat.long()
    if flat.numel() and (flat.min() < 0 or flat.max() >= n_actions):
        raise ValueError(f"actions must lie in [0, {n_actions}), got {flat.min().item()}..{flat.max().item()}")
    counts = torch.bincount(flat, minlength=n_actions).double()
    return (counts / max(flat.numel(), 1)).tolist()

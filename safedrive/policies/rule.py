"""A hand-written reference policy on the flat normalised Kinematics observation (gym and envpool backends).

The rule, per observation: keep the speed (``IDLE``); when the time to collision with the nearest vehicle
ahead in the ego's lane falls under ``ttc`` seconds, change to an adjacent lane that exists and is clear
(the left one first, as for overtaking), else brake (``SLOWER``). A lane is clear when no vehicle in it is
within ``front_gap`` metres ahead or ``rear_gap`` metres behind (bumper to bumper) and the time to
collision with its nearest vehicle ahead is at least ``ttc`` too: moving behind another slow vehicle
does not help, since ``SLOWER`` cannot take the ego below highway-env's lowest target speed (20 m/s).

Lanes are bands ``LANE_WIDTH`` wide around the centres ``0, 4, 8, ...`` m (lane 0 is the leftmost;
``LANE_LEFT`` moves to the lane below). A vehicle occupies every lane its 2 m wide body overlaps, so one
changing lanes blocks both. De-normalisation follows :mod:`safedrive.analysis.attribution`.
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from safedrive.envs.highway import ACTION_NAMES, LANE_WIDTH, VEHICLE_LENGTH, VEHICLE_WIDTH, denormalize
from transforms.args import AT_LEAST_ONE, NON_NEGATIVE, check

__all__ = ["RulePolicy", "TTCShield", "rule_actor"]

ACTION_INDEX = {name: index for index, name in enumerate(ACTION_NAMES)}
LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER = (
    ACTION_INDEX[name] for name in ("LANE_LEFT", "IDLE", "LANE_RIGHT", "FASTER", "SLOWER")
)
# a vehicle's centre within this lateral distance of a lane's centre means its body overlaps the lane
OCCUPIES = (LANE_WIDTH + VEHICLE_WIDTH) / 2


def lane_change(action: torch.Tensor) -> torch.Tensor:
    """Where ``action`` is LANE_LEFT or LANE_RIGHT."""
    return (action == LANE_LEFT) | (action == LANE_RIGHT)


class RulePolicy(nn.Module):
    """Keep speed; on a short time to collision ahead change to a clear adjacent lane, else brake.

    Args:
        lanes_count: the road's number of lanes (sets the ``y`` normalisation and the lane bounds).
        ttc: the time-to-collision threshold, in seconds, with the nearest vehicle ahead in the ego's lane.
        front_gap: a target lane is clear if no vehicle in it is less than this bumper gap ahead, in metres,
            and its time to collision ahead is at least ``ttc``.
        rear_gap: ... and no vehicle is less than this bumper gap behind, in metres (highway-env observes
            vehicles only up to 10 m centre to centre behind the ego).

    Examples:
        >>> import torch
        >>> obs = torch.zeros(10, 7)
        >>> obs[0] = torch.tensor([1.0, 0.5, 4 / 12, 25 / 80, 0.0, 1.0, 0.0])  # middle lane, 25 m/s
        >>> policy = RulePolicy(lanes_count=3)
        >>> policy(obs.flatten()).item()  # empty road: IDLE
        1
        >>> obs[1] = torch.tensor([1.0, 30 / 200, 0.0, -10 / 80, 0.0, 1.0, 0.0])  # 25 m gap, closing at 10 m/s
        >>> policy(obs.flatten()).item()  # TTC 2.5 s, left lane clear: LANE_LEFT
        0
    """

    def __init__(self, lanes_count: int, ttc: float = 8.0, front_gap: float = 5.0, rear_gap: float = 3.0) -> None:
        super().__init__()
        check("lanes_count", lanes_count, AT_LEAST_ONE)
        for name, value in (("ttc", ttc), ("front_gap", front_gap), ("rear_gap", rear_gap)):
            check(name, value, NON_NEGATIVE)
        self.lanes_count = int(lanes_count)
        self.ttc = float(ttc)
        self.front_gap = float(front_gap)
        self.rear_gap = float(rear_gap)

    def time_to_collision(self, vehicles: torch.Tensor, ego_centre: torch.Tensor) -> torch.Tensor:
        """``[N]`` seconds until the ego reaches the nearest vehicle ahead in its lane (``inf``: never)."""
        others = vehicles[:, 1:]
        dx, closing = others[..., 1], -others[..., 3]
        in_lane = self._occupies(vehicles, ego_centre) & (dx > 0)
        nearest = torch.where(in_lane, dx, torch.inf).argmin(dim=-1, keepdim=True)
        found = in_lane.gather(-1, nearest).squeeze(-1)
        gap = (dx.gather(-1, nearest).squeeze(-1) - VEHICLE_LENGTH).clamp_min(0.0)
        speed = closing.gather(-1, nearest).squeeze(-1)
        ttc = torch.where(speed > 0, gap / speed.clamp_min(1e-6), torch.inf)
        return torch.where(found, ttc, torch.inf)

    def lane_clear(self, vehicles: torch.Tensor, ego_centre: torch.Tensor, offset: int) -> torch.Tensor:
        """``[N]`` whether the lane ``offset`` lanes from the ego's exists and has room to move into."""
        exists, alongside, ttc = self.lane_view(vehicles, ego_centre, offset)
        return exists & ~alongside & (ttc >= self.ttc)

    def lane_view(
        self, vehicles: torch.Tensor, ego_centre: torch.Tensor, offset: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``[N]`` each, of the lane ``offset`` lanes from the ego's: whether it exists, whether a vehicle in it is
        within the gaps (``front_gap`` ahead, ``rear_gap`` behind), and the ego's time to collision there."""
        centre = ego_centre + offset * LANE_WIDTH
        exists = (centre > -LANE_WIDTH / 2) & (centre < LANE_WIDTH * (self.lanes_count - 0.5))
        dx = vehicles[:, 1:, 1]
        near = (dx < VEHICLE_LENGTH + self.front_gap) & (dx > -(VEHICLE_LENGTH + self.rear_gap))
        alongside = (self._occupies(vehicles, centre) & near).any(dim=-1)
        return exists, alongside, self.time_to_collision(vehicles, centre)

    @staticmethod
    def _occupies(vehicles: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
        """``[N, V-1]`` whether each present other vehicle overlaps the lane centred at ``centre`` (absolute)."""
        others = vehicles[:, 1:]
        y = vehicles[:, :1, 2] + others[..., 2]
        return (others[..., 0] > 0.5) & ((y - centre.unsqueeze(-1)).abs() < OCCUPIES)

    def locate(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The de-normalised vehicle rows ``[N, V, 7]`` of flat observations ``[N, 7 V]``, the ego's lane index
        ``[N]`` and that lane's centre ``[N]`` (m)."""
        vehicles = denormalize(observation, self.lanes_count)
        lane = torch.round(vehicles[:, 0, 2] / LANE_WIDTH).clamp(0, self.lanes_count - 1)
        return vehicles, lane, lane * LANE_WIDTH

    def assess(self, observation: torch.Tensor) -> dict[str, torch.Tensor]:
        """``[N]`` flags per flat observation ``[N, 7 V]``: ``danger`` (a short time to collision ahead),
        ``left`` / ``right`` (that lane is clear), ``left_exists`` / ``right_exists``, and ``action``
        (the rule's choice)."""
        vehicles, lane, centre = self.locate(observation)
        danger = self.time_to_collision(vehicles, centre) < self.ttc
        left, right = self.lane_clear(vehicles, centre, -1), self.lane_clear(vehicles, centre, +1)
        action = torch.full(lane.shape, IDLE, dtype=torch.long, device=lane.device)
        action = torch.where(danger, torch.where(left, LANE_LEFT, torch.where(right, LANE_RIGHT, SLOWER)), action)
        return {
            "danger": danger,
            "left": left,
            "right": right,
            "left_exists": lane > 0,
            "right_exists": lane < self.lanes_count - 1,
            "action": action,
        }

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """Maps observations ``[..., 7 V]`` to meta-action indices ``[...]`` (``torch.long``)."""
        batch = observation.shape[:-1]
        action = self.assess(observation.reshape(-1, observation.shape[-1]))["action"]
        return action.reshape(batch).to(observation.device)


class TTCShield(RulePolicy):
    """The rule as a shield (:class:`transforms.ActionShield`): the agent's meta-action where it is safe,
    else the rule's own.

    An action is unsafe when it changes to a lane that is not clear, or when it stays in a lane with
    a short time to collision ahead (``IDLE``, ``FASTER``, ``SLOWER``, or a lane change towards the
    road's edge, which keeps the lane). Then the rule's action replaces it: a clear adjacent lane,
    else ``SLOWER``. The arguments are :class:`RulePolicy`'s.

    Examples:
        >>> import torch
        >>> obs = torch.zeros(10, 7)
        >>> obs[0] = torch.tensor([1.0, 0.5, 4 / 12, 25 / 80, 0.0, 1.0, 0.0])  # middle lane, 25 m/s
        >>> obs[1] = torch.tensor([1.0, 30 / 200, 0.0, -10 / 80, 0.0, 1.0, 0.0])  # TTC 2.5 s ahead
        >>> shield = TTCShield(lanes_count=3)
        >>> shield(obs.flatten(), torch.tensor(3)).item()  # FASTER into the car ahead: LANE_LEFT instead
        0
        >>> shield(obs.flatten(), torch.tensor(2)).item()  # LANE_RIGHT is clear too: kept
        2
    """

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """The meta-actions ``[...]`` to execute, for observations ``[..., 7 V]`` and proposed actions ``[...]``."""
        flags = self.assess(observation.reshape(-1, observation.shape[-1]))
        proposed = action.reshape(-1).to(device=flags["action"].device, dtype=torch.long)
        keep_lane_safe = ~flags["danger"]
        safe = torch.where(
            proposed == LANE_LEFT,
            flags["left"] | (~flags["left_exists"] & keep_lane_safe),
            torch.where(
                proposed == LANE_RIGHT, flags["right"] | (~flags["right_exists"] & keep_lane_safe), keep_lane_safe
            ),
        )
        executed = torch.where(safe, proposed, flags["action"])
        return executed.reshape(action.shape).to(device=action.device, dtype=action.dtype)


def rule_actor(lanes_count: int, ttc: float = 8.0, **kwargs: float) -> TensorDictModule:
    """:class:`RulePolicy` as a TensorDict module (``"observation"`` -> ``"action"``), e.g. for a Collector.

    Args:
        lanes_count: the road's number of lanes.
        ttc: the time-to-collision threshold, in seconds.
        **kwargs: ``front_gap`` and ``rear_gap`` of :class:`RulePolicy`.
    """
    return TensorDictModule(RulePolicy(lanes_count, ttc, **kwargs), in_keys=["observation"], out_keys=["action"])

"""A gap-acceptance rule for highway-env's unsignalised crossing (``intersection-v0``), and the same rule as a shield.

The ego drives a fixed route through the crossing and chooses only its speed (``SLOWER``, ``IDLE``, ``FASTER``).
The rule goes (``FASTER``) unless going would bring the ego too near another vehicle, and then waits (``SLOWER``).
Per observation:

- The ego's route is the road's: highway-env starts it on the southern approach (``o0``, along ``x = 2`` m towards
  the centre) and sends it to ``destination`` (``o1``: a left turn of radius 13 m, ``o2``: straight on, ``o3``: a
  right turn of radius 9 m), :func:`route` as points every half metre.
- Going, the ego moves along its route at ``speed`` m/s from its current speed (a first-order lag of ``lag`` s,
  highway-env's speed controller). Every other vehicle moves on at its observed velocity.
- Going is unsafe when, within ``horizon`` seconds (every ``step`` s), the ego's body, where it is within ``margin``
  seconds of that time, overlaps another vehicle's grown by ``buffer`` metres on every side (the separating-axis
  test on the other vehicle's axes, both bodies highway-env's 5 m by 2 m). A vehicle behind the ego on its approach
  is ignored: it follows.
- The ego waits while going is unsafe and it can still stop short of the crossing (it needs ``brake`` seconds of
  its speed to stop); past that point it goes on, since the crossing is the worst place to stop. It also waits
  behind a vehicle ahead in its lane that it would close on within ``headway`` seconds (a 2 m gap kept).

The observation is highway-env's normalised absolute Kinematics (``absolute: true``, ``features_range`` of
``+-position_range`` m and ``+-velocity_range`` m/s, as ``conf/env/intersection.yaml`` sets it), flat.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from safedrive.envs.highway import (
    CROSSING_EXITS,
    FEATURES,
    LANE_WIDTH,
    LONGITUDINAL_NAMES,
    VEHICLE_LENGTH,
    VEHICLE_WIDTH,
)
from transforms.args import NON_NEGATIVE, POSITIVE, check

__all__ = ["GapRule", "GapShield", "route"]

SLOWER, IDLE, FASTER = (LONGITUDINAL_NAMES.index(name) for name in ("SLOWER", "IDLE", "FASTER"))
SAME_HEADING = math.cos(math.radians(25.0))
# highway_env IntersectionEnv._make_road: the approach ends this far from the centre; the turns' radii; lane lengths
OUTER = 9.0 + LANE_WIDTH / 2
RIGHT_RADIUS, LEFT_RADIUS = 9.0, 13.0
ACCESS = 100.0


def route(destination: str, spacing: float = 0.5) -> torch.Tensor:
    """``[P, 2]`` points every ``spacing`` metres along the ego's route from the southern approach's start to
    ``destination``'s exit lane's end (highway-env's lanes ``o0 -> ir0``, the turn, ``il* -> o*``).

    >>> points = route("o1")
    >>> points[0].tolist(), points[-1].round().tolist()  # from (2, 111) to 100 m along the western exit
    ([2.0, 111.0], [-111.0, -2.0])
    """
    if destination not in CROSSING_EXITS:
        raise ValueError(f"destination={destination!r} is not allowed; destination must be one of {CROSSING_EXITS}")
    half = LANE_WIDTH / 2
    approach = torch.stack(
        [torch.full((int(ACCESS / spacing),), half), ACCESS + OUTER - torch.arange(0, ACCESS, spacing)], -1
    )
    if destination == "o2":
        crossing = torch.stack(
            [torch.full((int(2 * OUTER / spacing),), half), OUTER - torch.arange(0, 2 * OUTER, spacing)], -1
        )
        end, direction = torch.tensor([half, -OUTER]), torch.tensor([0.0, -1.0])
    else:
        left = destination == "o1"
        radius = LEFT_RADIUS if left else RIGHT_RADIUS
        centre = torch.tensor([-OUTER if left else OUTER, OUTER])
        angles = torch.arange(0, math.pi / 2, spacing / radius)
        side = 1.0 if left else -1.0
        crossing = centre + radius * torch.stack([side * torch.cos(angles), -torch.sin(angles)], -1)
        end = centre + radius * torch.tensor([0.0, -1.0])
        direction = torch.tensor([-side, 0.0])
    exit_lane = end + torch.arange(0, ACCESS + spacing / 2, spacing)[:, None] * direction
    return torch.cat([approach, crossing, exit_lane])


class GapRule(nn.Module):
    """Go along the route when no other vehicle comes near the ego's passage, else wait (the module docstring).

    Args:
        destination: the ego's exit (``env.config.destination``): ``o1``, ``o2`` or ``o3``.
        buffer: the metres by which another vehicle's body is grown on every side for the overlap test.
        margin: the seconds either side of each time at which the ego's route position counts.
        horizon: the seconds ahead over which going is checked.
        step: the seconds between the checked times.
        speed: the ego's speed when going, in m/s (``intersection-v0``'s fastest target speed).
        lag: the ego's speed controller's time constant, in seconds.
        brake: the seconds of its current speed that the ego needs to stop.
        headway: the seconds within which closing on a vehicle ahead in the ego's lane makes it wait.
        position_range: the observation's position half-range, in metres (``features_range.x``).
        velocity_range: the observation's velocity half-range, in m/s (``features_range.vx``).

    Examples:
        >>> import torch
        >>> obs = torch.zeros(15, 7)
        >>> obs[0] = torch.tensor([1.0, 2 / 100, 30 / 100, 0.0, -9 / 20, 0.0, -1.0])  # 19 m short of the crossing
        >>> rule = GapRule("o1")
        >>> rule(obs.flatten()).item()  # nobody else: FASTER
        2
        >>> obs[1] = torch.tensor([1.0, -30 / 100, 2 / 100, 9 / 20, 0.0, 1.0, 0.0])  # 30 m west, heading east
        >>> rule(obs.flatten()).item()  # it reaches the ego's turn as the ego does: SLOWER
        0
    """

    def __init__(
        self,
        destination: str = "o1",
        buffer: float = 0.0,
        margin: float = 0.0,
        horizon: float = 4.0,
        step: float = 0.25,
        speed: float = 9.0,
        lag: float = 0.6,
        brake: float = 1.2,
        headway: float = 1.5,
        position_range: float = 100.0,
        velocity_range: float = 20.0,
    ) -> None:
        super().__init__()
        ranges = {"position_range": position_range, "velocity_range": velocity_range}
        for name, value in ({"horizon": horizon, "step": step, "speed": speed} | ranges).items():
            check(name, value, POSITIVE)
        for name, value in {"buffer": buffer, "margin": margin, "lag": lag, "brake": brake, "headway": headway}.items():
            check(name, value, NON_NEGATIVE)
        self.buffer, self.margin, self.speed, self.lag = float(buffer), float(margin), float(speed), float(lag)
        self.brake, self.headway = float(brake), float(headway)
        scale = (1.0, position_range, position_range, velocity_range, velocity_range, 1.0, 1.0)
        self.register_buffer("scale", torch.tensor(scale), persistent=False)
        points = route(destination)
        tangents = torch.nn.functional.normalize(
            torch.cat([points[1:] - points[:-1], points[-1:] - points[-2:-1]]), dim=-1
        )
        self.register_buffer("route", points, persistent=False)
        self.register_buffer("tangents", tangents, persistent=False)
        self.register_buffer("times", torch.arange(0.0, horizon + step / 2, step), persistent=False)
        self.spacing = float((self.route[1] - self.route[0]).norm())
        self.crossing = int(ACCESS / self.spacing)  # the route index where the approach ends

    def vehicles(self, observation: torch.Tensor) -> torch.Tensor:
        """Flat observations ``[N, 7 V]`` -> vehicle rows ``[N, V, 7]`` in metres and m/s."""
        return observation.unflatten(-1, (-1, len(FEATURES))) * self.scale.to(observation.device)

    def ego_path(self, ego: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The ego's route index ``[N]``, and its positions and headings going ``[N, T, 3, 2]`` at each checked time,
        ``margin`` before it and ``margin`` after it."""
        index = (self.route[None] - ego[:, None, 1:3]).norm(dim=-1).argmin(dim=-1)
        now = ego[:, 3:5].norm(dim=-1).clamp(max=self.speed)[:, None, None]
        shifts = torch.tensor([-self.margin, 0.0, self.margin], device=ego.device)
        t = (self.times[:, None] + shifts).clamp_min(0.0)[None]
        lag = max(self.lag, 1e-6)
        driven = self.speed * t - (self.speed - now) * lag * (1.0 - torch.exp(-t / lag))
        ahead = (index[:, None, None] + torch.round(driven / self.spacing).long()).clamp(max=len(self.route) - 1)
        return index, self.route[ahead], self.tangents[ahead]

    def follows(self, ego: torch.Tensor, others: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``[N, V-1]`` each: whether each other vehicle is in the ego's lane, heading its way, behind it or ahead."""
        heading, other_heading = ego[:, None, 5:7], others[..., 5:7]
        aligned = (other_heading * heading).sum(-1) > SAME_HEADING
        offset = others[..., 1:3] - ego[:, None, 1:3]
        along = (offset * heading).sum(-1)
        across = (offset - along.unsqueeze(-1) * heading).norm(dim=-1)
        same_lane = aligned & (across < LANE_WIDTH / 2) & (others[..., 0] > 0.5)
        return same_lane & (along < 0), same_lane & (along > 0)

    def overlaps(self, path: torch.Tensor, heading: torch.Tensor, others: torch.Tensor) -> torch.Tensor:
        """``[N, T, 3, V-1]`` whether the ego's body at each route position ``path`` ``[N, T, 3, 2]`` (headings
        ``heading``) overlaps each other vehicle's, grown by ``buffer``, moved on at its velocity to that time: on the
        other vehicle's axes, the ego's extent there (its rotated half-sizes) plus the other's half-sizes."""
        moved = others[:, None, :, 1:3] + self.times[None, :, None, None] * others[:, None, :, 3:5]  # [N, T, V-1, 2]
        axis = others[:, None, None, :, 5:7]  # [N, 1, 1, V-1, 2]: the other's heading
        offset = path[:, :, :, None] - moved[:, :, None]  # [N, T, 3, V-1, 2]
        along = (offset * axis).sum(-1)
        across = offset[..., 0] * axis[..., 1] - offset[..., 1] * axis[..., 0]
        cos = (heading[:, :, :, None] * axis).sum(-1).abs()
        sin = (heading[:, :, :, None, 0] * axis[..., 1] - heading[:, :, :, None, 1] * axis[..., 0]).abs()
        long_reach = (VEHICLE_LENGTH * (1 + cos) + VEHICLE_WIDTH * sin) / 2 + self.buffer
        side_reach = (VEHICLE_WIDTH * (1 + cos) + VEHICLE_LENGTH * sin) / 2 + self.buffer
        return (along.abs() < long_reach) & (across.abs() < side_reach)

    def assess(self, observation: torch.Tensor) -> dict[str, torch.Tensor]:
        """``[N]`` flags per flat observation ``[N, 7 V]``: ``conflict`` (going brings another vehicle too near),
        ``committed`` (too near the crossing to stop short of it), ``close`` (a vehicle ahead within the headway)
        and ``action`` (the rule's)."""
        vehicles = self.vehicles(observation)
        ego, others = vehicles[:, 0], vehicles[:, 1:]
        index, path, heading = self.ego_path(ego)
        behind, ahead = self.follows(ego, others)
        near = self.overlaps(path, heading, others).any(dim=(1, 2)) & (others[..., 0] > 0.5) & ~behind & ~ahead
        speed = ego[:, 3:5].norm(dim=-1)
        committed = index * self.spacing + self.brake * speed >= self.crossing * self.spacing
        conflict = near.any(dim=-1)
        gap = (others[..., 1:3] - ego[:, None, 1:3]).norm(dim=-1) - VEHICLE_LENGTH
        closing = ((ego[:, None, 3:5] - others[..., 3:5]) * ego[:, None, 5:7]).sum(-1).clamp_min(0.0)
        close = (ahead & (gap < 2.0 + self.headway * closing)).any(dim=-1)
        wait = (conflict & ~committed) | close
        action = torch.where(wait, SLOWER, FASTER)
        return {"conflict": conflict, "committed": committed, "close": close, "action": action}

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """Maps observations ``[..., 7 V]`` to meta-action indices ``[...]`` (``torch.long``)."""
        batch = observation.shape[:-1]
        action = self.assess(observation.reshape(-1, observation.shape[-1]))["action"]
        return action.reshape(batch).to(observation.device)


class GapShield(GapRule):
    """The gap rule as a shield (:class:`transforms.ActionShield`): the agent's speed choice unless the rule waits,
    and then ``SLOWER``. ``SLOWER`` is always kept. The arguments are :class:`GapRule`'s.

    Examples:
        >>> import torch
        >>> obs = torch.zeros(15, 7)
        >>> obs[0] = torch.tensor([1.0, 2 / 100, 30 / 100, 0.0, -9 / 20, 0.0, -1.0])
        >>> obs[1] = torch.tensor([1.0, -30 / 100, 2 / 100, 9 / 20, 0.0, 1.0, 0.0])
        >>> shield = GapShield("o1")
        >>> shield(obs.flatten(), torch.tensor(2)).item()  # FASTER into the crossing car's passage: SLOWER
        0
        >>> obs[1, 0] = 0.0  # nobody there
        >>> shield(obs.flatten(), torch.tensor(1)).item()  # IDLE is kept
        1
    """

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        """The meta-actions ``[...]`` to execute, for observations ``[..., 7 V]`` and proposed actions ``[...]``."""
        wait = self.assess(observation.reshape(-1, observation.shape[-1]))["action"] == SLOWER
        proposed = action.reshape(-1).to(device=wait.device, dtype=torch.long)
        executed = torch.where(wait, SLOWER, proposed)
        return executed.reshape(action.shape).to(device=action.device, dtype=action.dtype)

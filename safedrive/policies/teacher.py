"""A reference policy as a function of the observation: the teacher of teacher-guided PPO.

It is any reference policy that ``safedrive.evaluate --rule`` runs: the hand-written rule, or a constant
meta-action, either one behind the time-to-collision shield or not, and a constant meta-action that changes lanes
early (``change_ttc``: where the rule at that threshold changes lanes). Like the rule and the shield, it reads the
flat normalised Kinematics observation alone, so it labels any state the learner visits.
"""

from __future__ import annotations

import torch
from torch import nn

from safedrive.common.errors import ConfigError
from safedrive.envs.highway import META_ACTIONS
from safedrive.policies.rule import LANE_LEFT, LANE_RIGHT, RulePolicy, TTCShield
from transforms.args import BOOLEAN, NON_NEGATIVE, OneOf, Optional, check

__all__ = ["Teacher"]


class Teacher(nn.Module):
    """The rule (``constant=None``) or one meta-action throughout; behind the shield with ``shield=True``.

    Args:
        lanes_count: the road's number of lanes.
        constant: a meta-action name (``slower``, ``idle``, ``left``, ``right``, ``faster``), or ``None`` for the
            rule of :class:`~safedrive.policies.rule.RulePolicy`.
        shield: put :class:`~safedrive.policies.rule.TTCShield` (its ``ttc``, ``front_gap`` and ``rear_gap``)
            between the policy and the env. The rule already makes the shield's choices: the shield changes
            nothing in front of it.
        ttc: the rule's and the shield's time-to-collision threshold, in seconds.
        front_gap: the bumper gap ahead, in metres, under which a lane is not clear.
        rear_gap: ... and behind.
        change_ttc: with a ``constant``, change to a clear adjacent lane where the rule at this time-to-collision
            threshold (s) would, before the shield must (its ``ttc``), and keep the constant elsewhere; ``None``:
            the constant throughout.
        last_ttc: a last-moment swerve: where the time to collision ahead is under this (s) and the action (the
            shield's, behind the shield) keeps the lane, change to an adjacent lane that is free ahead (its time
            to collision at least ``ttc``) with no vehicle beside the ego (bumpers overlapping), ignoring the
            gaps (the left lane first, as the rule orders them). ``None``: never. A crash then is near-certain in
            the lane: ``SLOWER`` cannot go under the lowest target speed.

    Examples:
        >>> obs = torch.zeros(10, 7)
        >>> obs[0] = torch.tensor([1.0, 0.5, 4 / 12, 25 / 80, 0.0, 1.0, 0.0])  # middle lane, 25 m/s
        >>> teacher = Teacher(lanes_count=3, constant="slower", shield=True)
        >>> teacher(obs.flatten()).item()  # an empty road: SLOWER, as asked
        4
        >>> obs[1] = torch.tensor([1.0, 30 / 200, 0.0, -10 / 80, 0.0, 1.0, 0.0])  # TTC 2.5 s ahead
        >>> teacher(obs.flatten()).item()  # the shield overrules SLOWER: LANE_LEFT
        0
        >>> obs[1] = torch.tensor([1.0, 45 / 200, 0.0, -2 / 80, 0.0, 1.0, 0.0])  # TTC 20 s: safe for the shield
        >>> teacher(obs.flatten()).item()
        4
        >>> early = Teacher(lanes_count=3, constant="slower", shield=True, change_ttc=25.0)
        >>> early(obs.flatten()).item()  # 20 s is under 25 s: LANE_LEFT, ahead of the shield
        0
    """

    def __init__(
        self,
        lanes_count: int,
        constant: str | None = "slower",
        shield: bool = True,
        ttc: float = 8.0,
        front_gap: float = 5.0,
        rear_gap: float = 3.0,
        change_ttc: float | None = None,
        last_ttc: float | None = None,
    ) -> None:
        super().__init__()
        check("constant", constant, Optional(OneOf(META_ACTIONS)))
        check("shield", shield, BOOLEAN)
        check("change_ttc", change_ttc, Optional(NON_NEGATIVE))
        if change_ttc is not None and constant is None:
            raise ConfigError("change_ttc: the rule changes lanes at its own ttc; give it with a constant only")
        self.constant, self.shield, self.change_ttc = constant, shield, change_ttc
        check("last_ttc", last_ttc, Optional(NON_NEGATIVE))
        self.last_ttc = last_ttc
        self.beside = RulePolicy(lanes_count, ttc, front_gap=0.0, rear_gap=0.0)  # the gaps of a swerve
        self.rule = (TTCShield if shield else RulePolicy)(lanes_count, ttc, front_gap, rear_gap)
        self.planner = None if change_ttc is None else RulePolicy(lanes_count, change_ttc, front_gap, rear_gap)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """The meta-action indices ``[...]`` (``torch.long``) for observations ``[..., 7 V]``."""
        action = self.planned(observation)
        return action if self.last_ttc is None else self.swerve(observation, action)

    def planned(self, observation: torch.Tensor) -> torch.Tensor:
        """The action before the last-moment swerve: the rule's, or the constant's (changed early, shielded)."""
        if self.constant is None:
            return RulePolicy.forward(self.rule, observation)
        action = torch.full(observation.shape[:-1], META_ACTIONS[self.constant], dtype=torch.long)
        if self.planner is not None:
            action = self.change_early(observation, action)
        return self.rule(observation, action) if self.shield else action.to(observation.device)

    def swerving(self, observation: torch.Tensor) -> torch.Tensor:
        """``[...]`` (``torch.bool``): where the last-moment swerve (``last_ttc``) changes the action; nowhere
        without it."""
        action = self.planned(observation)
        if self.last_ttc is None:
            return torch.zeros(action.shape, dtype=torch.bool, device=action.device)
        return self.swerve(observation, action) != action

    def swerve(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``action``, or where the time to collision ahead is under ``last_ttc`` and ``action`` keeps the lane,
        a change to an adjacent lane free ahead at ``ttc`` with no vehicle beside the ego (the left one first)."""
        vehicles, _, centre = self.beside.locate(observation.reshape(-1, observation.shape[-1]))
        last = self.beside.time_to_collision(vehicles, centre) < self.last_ttc
        sides = [(self.beside.lane_clear(vehicles, centre, -1), LANE_LEFT)]
        sides.append((self.beside.lane_clear(vehicles, centre, +1), LANE_RIGHT))
        (one_clear, one), (other_clear, other) = sides
        kept = action.reshape(-1).to(last.device)
        keeps = (kept != LANE_LEFT) & (kept != LANE_RIGHT)
        change = torch.where(one_clear, one, torch.where(other_clear, other, kept))
        return torch.where(last & keeps, change, kept).reshape(action.shape)

    def change_early(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``action`` where the planner (the rule at ``change_ttc``) sees no danger, else a clear adjacent lane (the
        left one first), else ``action``."""
        flags = self.planner.assess(observation.reshape(-1, observation.shape[-1]))
        kept = action.reshape(-1).to(flags["left"].device)
        change = torch.where(flags["left"], LANE_LEFT, torch.where(flags["right"], LANE_RIGHT, kept))
        return torch.where(flags["danger"], change, kept).reshape(action.shape)

    def extra_repr(self) -> str:
        keys = ("constant", "shield", "change_ttc", "last_ttc")
        return ", ".join(f"{key}={getattr(self, key)}" for key in keys)

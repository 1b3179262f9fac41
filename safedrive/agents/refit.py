"""A last cloning pass of a teacher-guided student on its own aggregated dataset, the teacher's swerves weighted.

A student trained with ``variant.agent.aggregate`` (DAgger) keeps in its checkpoint the last ``aggregate`` states
it visited, each with its teacher's action. :func:`refit` trains its actor alone on them: cross-entropy toward
those actions, for ``epochs`` shuffled passes in minibatches, Adam at ``lr``, each state where the teacher's
last-moment swerve (``teacher.last_ttc``) changes its action counting ``swerve_weight`` times. No env runs and no
PPO term pulls against it; the critic is not touched, nor the observation statistics.

The swerves are 5 to 7 states in 10,000: in training, with the floor of the teacher term and PPO's own loss, a
student agrees with its teacher on 99.4% of its states and on 10% to 38% of the swerves. A pass with them
weighted teaches them, at the price of more lane changes where the teacher keeps its lane
(docs/safety/driver.md#the-ablation). :func:`fit` measures both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn

from safedrive.agents.aggregate import contents, from_state
from safedrive.common.errors import ConfigError
from safedrive.models.networks import policy_logits
from safedrive.policies.rule import lane_change

CHUNK = 20000  # states per forward pass when measuring


@dataclass(frozen=True)
class RefitSettings:
    """The pass: the swerve states' weight (>= 0), the passes over the dataset, Adam's rate, the minibatch size
    and the seed of the shuffles.

    Three epochs at 3e-5 were chosen over one at 1e-4 on held-out evaluation episodes (eval seeds 777 and 2024):
    closer to the teacher over five students, and less spread between them
    (docs/safety/driver.md#the-pass-chosen-on-held-out-episodes)."""

    swerve_weight: float = 100.0
    epochs: int = 3
    lr: float = 3e-5
    minibatch: int = 256
    seed: int = 0


def aggregated(state: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor]:
    """The observations and teacher actions of a checkpoint's aggregated dataset; a checkpoint without one (not a
    kickstart run with ``variant.agent.aggregate``) is an error."""
    saved = state.get("kickstart", {}).get("aggregate")
    if saved is None:
        raise ConfigError("its checkpoint holds no aggregated dataset: train with variant.agent.aggregate")
    observation, taught = contents(from_state(saved, torch.device("cpu")))
    return observation.float(), taught.long()


def best_actions(actor: Any, observation: torch.Tensor) -> torch.Tensor:
    """The actor's most likely action on each of ``observation``'s states."""
    with torch.no_grad():
        chunks = observation.split(CHUNK)
        return torch.cat([policy_logits(actor, TensorDict({"observation": c}, [len(c)])).argmax(-1) for c in chunks])


def fit(actor: Any, observation: torch.Tensor, taught: torch.Tensor, swerving: torch.Tensor) -> dict[str, float]:
    """How well ``actor`` copies ``taught``: its agreement, the swerves and the teacher's lane changes it makes,
    and its lane changes where the teacher makes none (``false_changes``)."""
    best = best_actions(actor, observation)
    agree, changes = best == taught, lane_change(taught)
    return {
        "agreement": float(agree.float().mean()),
        "swerves": int(swerving.sum()),
        "swerves_agreed": int((agree & swerving).sum()),
        "lane_changes": int(changes.sum()),
        "lane_changes_agreed": int((agree & changes).sum()),
        "false_changes": int((lane_change(best) & ~changes).sum()),
    }


def refit(
    actor: Any,
    teacher: Any,
    observation: torch.Tensor,
    taught: torch.Tensor,
    settings: RefitSettings,
    step: Callable[[], None] = lambda: None,
) -> dict[str, Any]:
    """Trains ``actor`` in place on the dataset (see the module's docstring); ``step`` is called after each
    minibatch. Returns :func:`fit` before the pass and after each epoch."""
    swerving = torch.cat([teacher.swerving(chunk) for chunk in observation.split(CHUNK)])
    weights = torch.where(swerving, settings.swerve_weight, 1.0)
    record: dict[str, Any] = {"before": fit(actor, observation, taught, swerving), "epochs": []}
    params = [p for p in actor.parameters() if p.requires_grad]
    optimizer = torch.optim.Adam(params, lr=settings.lr)
    generator = torch.Generator().manual_seed(settings.seed)
    for _ in range(settings.epochs):
        for index in torch.randperm(len(taught), generator=generator).split(settings.minibatch):
            logits = policy_logits(actor, TensorDict({"observation": observation[index]}, [len(index)]))
            each = nn.functional.cross_entropy(logits, taught[index], reduction="none")
            loss = (each * weights[index]).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            step()
        record["epochs"].append(fit(actor, observation, taught, swerving))
    return record

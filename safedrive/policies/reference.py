"""Reference policies: a constant meta-action, uniform random meta-actions, and a trained checkpoint's actor.

Each is a callable on a tensordict that sets ``action``, a meta-action index
(:data:`safedrive.envs.highway.ACTION_NAMES`), as TorchRL's collectors and
:func:`safedrive.analysis.episodes.run_episodes` call a policy. The hand-written rule and the shield's rule are in
:mod:`safedrive.policies.rule`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor

from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.envs.highway import N_ACTIONS
from safedrive.models.networks import make_actor, model_keys, policy_logits


class ConstantPolicy:
    """Always the same meta-action."""

    def __init__(self, action: int) -> None:
        self.action = action

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        return td.set("action", torch.full(td.batch_size, self.action, dtype=torch.int64))


class RandomPolicy:
    """Uniform meta-actions from its own seeded generator."""

    def __init__(self, seed: int, n_actions: int = N_ACTIONS) -> None:
        self.generator = torch.Generator().manual_seed(seed)
        self.n_actions = n_actions

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        return td.set("action", torch.randint(self.n_actions, td.batch_size, generator=self.generator))


class TrainedPolicy:
    """A trained actor, deterministic (its most likely meta-action); picklable, for worker processes."""

    def __init__(self, actor: torch.nn.Module) -> None:
        self.actor = actor

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.actor(td)


class GreedyPolicy:
    """A trained actor's most likely meta-action on one flat observation (a 0-d tensor), for the one-env replays
    of :mod:`safedrive.analysis.hindsight`; picklable."""

    def __init__(self, actor: torch.nn.Module) -> None:
        self.actor = actor

    def __call__(self, observation: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return policy_logits(self.actor, TensorDict({"observation": observation[None]}, [1])).argmax(-1)[0]


def load_policy(checkpoint: Path) -> TrainedPolicy:
    state = load_checkpoint(checkpoint)
    return TrainedPolicy(load_actor(state, *policy_shape(state)))


def load_actor(state: dict[str, Any], obs_dim: int, n_actions: int) -> ProbabilisticActor:
    """The checkpoint's policy, rebuilt from its model config for an env of ``obs_dim`` / ``n_actions``."""
    actor = make_actor(obs_dim, n_actions, state["config"]["model"])
    try:
        actor.load_state_dict(state["policy"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[-1].strip()
        raise ConfigError(
            f"the checkpoint's policy does not fit its config (observation {obs_dim}, {n_actions} actions): {first}"
        ) from None
    return actor.eval()


def policy_shape(state: dict[str, Any]) -> tuple[int, int]:
    """(observation size, number of actions) of a checkpoint's policy: an MLP's from its first and last layers;
    an attention encoder's (which embeds each vehicle row alone) from the env config it was trained on."""
    weights = [value for key, value in state["policy"].items() if key.endswith("weight")]
    if model_keys(state["config"]["model"])["name"] == "mlp":
        return weights[0].shape[1], weights[-1].shape[0]
    observation = state["config"]["env"]["config"]["observation"]
    return observation["vehicles_count"] * len(observation["features"]), weights[-1].shape[0]

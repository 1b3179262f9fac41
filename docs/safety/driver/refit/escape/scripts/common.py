"""Shared by the escape probe's scripts: a policy directory loaded once (its checkpoint, actor, greedy policy,
teacher and EnvPool keywords), the danger states, the escape network's features, and the gate's one rule."""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from torch import nn

from safedrive.agents.models import closing_rate
from safedrive.envs.backends._envpool_config import envpool_kwargs
from safedrive.policies.reference import GreedyPolicy, load_actor, policy_shape
from safedrive.training.checkpoint import load_checkpoint

DANGER_TTC = 5.0  # s: the danger states, where the time to collision ahead is under this
_CACHE: dict[str, "Loaded"] = {}


@dataclass
class Loaded:
    """A policy directory: its checkpoint ``state``, ``actor``, greedy ``policy`` on one flat observation, its
    config's ``teacher`` and the EnvPool keywords of its env."""

    state: dict[str, Any]
    actor: nn.Module
    policy: GreedyPolicy
    teacher: nn.Module
    kwargs: dict[str, Any]


def setup(run: str) -> Loaded:
    """The policy directory ``run``, loaded once per process."""
    if run not in _CACHE:
        torch.set_num_threads(1)
        state = load_checkpoint(Path(run) / "checkpoint.pt")
        actor = load_actor(state, *policy_shape(state))
        teacher = instantiate(state["config"]["variant"]["agent"]["teacher"])
        env = state["config"]["env"]
        _CACHE[run] = Loaded(state, actor, GreedyPolicy(actor), teacher, envpool_kwargs(env["id"], dict(env["config"])))
    return _CACHE[run]


def danger(teacher: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """``[N]`` whether the time to collision ahead in the ego's lane is under DANGER_TTC."""
    vehicles, _, centre = teacher.beside.locate(obs)
    return teacher.beside.time_to_collision(vehicles, centre) < DANGER_TTC


def feats(obs: torch.Tensor) -> torch.Tensor:
    """``[N, 80]``: flat observations ``[N, 70]`` and each vehicle row's closing rate."""
    return torch.cat([obs, closing_rate(obs.reshape(-1, 10, 7)).flatten(1)], -1)


def load_gate(path: str) -> dict[str, Any]:
    """fit_gate.py's escape network and its feature statistics (a pickled module: not ``weights_only``)."""
    return torch.load(path, weights_only=False)


def gated(gate: dict[str, Any], teacher: nn.Module, obs: torch.Tensor, action: torch.Tensor, delta: float):
    """The gate's rule on flat observations ``[N, 70]`` and their actions ``[N]``: at a danger state, the escape
    network's most likely clear action where its probability beats ``action``'s by more than ``delta``. Returns
    the actions ``[N]`` and where they were swapped ``[N]``."""
    with torch.no_grad():
        p = gate["net"]((feats(obs) - gate["mu"]) / gate["sd"]).sigmoid()
    best = p.argmax(-1)
    gain = p.gather(1, best[:, None]).squeeze(1) - p.gather(1, action[:, None]).squeeze(1)
    swap = danger(teacher, obs) & (best != action) & (gain > delta)
    return torch.where(swap, best, action), swap

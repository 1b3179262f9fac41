"""Shared by the escape probe's scripts: a policy directory's greedy driver, its teacher and EnvPool keywords,
and the escape network's features (the flat observation and each row's closing rate)."""

from pathlib import Path

import torch
from hydra.utils import instantiate
from tensordict import TensorDict

from safedrive.agents.models import closing_rate, policy_logits
from safedrive.envs.backends._envpool_config import envpool_kwargs
from safedrive.policies.reference import load_actor, policy_shape
from safedrive.training.checkpoint import load_checkpoint

DANGER_TTC = 5.0  # s: the danger states, where the time to collision ahead is under this
_CACHE: dict = {}


def setup(run: str):
    """(greedy policy on one flat observation, the run's teacher, EnvPool keywords), cached per process."""
    if run not in _CACHE:
        torch.set_num_threads(1)
        state = load_checkpoint(Path(run) / "checkpoint.pt")
        actor = load_actor(state, *policy_shape(state))
        teacher = instantiate(state["config"]["variant"]["agent"]["teacher"])
        env = state["config"]["env"]
        kwargs = envpool_kwargs(env["id"], dict(env["config"]))

        def policy(obs: torch.Tensor) -> int:
            with torch.no_grad():
                return int(policy_logits(actor, TensorDict({"observation": obs[None]}, [1])).argmax(-1)[0])

        _CACHE[run] = (policy, teacher, kwargs)
    return _CACHE[run]


def danger(teacher, obs: torch.Tensor) -> torch.Tensor:
    """``[N]`` whether the time to collision ahead in the ego's lane is under DANGER_TTC."""
    vehicles, _, centre = teacher.beside.locate(obs)
    return teacher.beside.time_to_collision(vehicles, centre) < DANGER_TTC


def feats(obs: torch.Tensor) -> torch.Tensor:
    """``[N, 80]``: flat observations ``[N, 70]`` and each vehicle row's closing rate."""
    return torch.cat([obs, closing_rate(obs.reshape(-1, 10, 7)).flatten(1)], -1)

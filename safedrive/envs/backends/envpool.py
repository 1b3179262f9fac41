"""The fast backend: EnvPool's C++ port of highway-env, ``num_envs`` envs in the training process.

About 2,000 or more steps/s per thread. This module maps a highway-env ``config`` onto EnvPool's keywords and
checks it (:mod:`._envpool_config`); it imports neither EnvPool nor TorchRL (the env is :mod:`._envpool_env`), except
inside :func:`raw_pool` and :func:`flat_observation`, for the tools that step a pool themselves.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

from omegaconf import MISSING

from safedrive.common.rules import check_table
from safedrive.envs.backends._envpool_config import envpool_kwargs
from transforms.args import AT_LEAST_ONE

if TYPE_CHECKING:
    import numpy as np
    import torch


@dataclass
class EnvPoolBackend:
    """EnvPool's C++ port of highway-env: ``num_envs`` envs in this process, stepped by ``num_threads`` threads."""

    name: str = MISSING
    num_envs: int = MISSING
    num_threads: int = MISSING
    resource_keys: ClassVar[tuple[str, ...]] = ("num_threads",)  # EnvPool's results do not depend on them

    def __post_init__(self) -> None:
        check_table(self, "backend", {"num_envs": AT_LEAST_ONE, "num_threads": AT_LEAST_ONE})

    @property
    def batch(self) -> tuple[str, int]:
        return "num_envs", self.num_envs

    @property
    def env_threads(self) -> int:
        return self.num_threads

    @property
    def episode_workers(self) -> int:
        return 1

    @classmethod
    def evaluation(cls, envs: int) -> EnvPoolBackend:
        """``envs`` envs on up to 2 threads."""
        return cls(name="envpool", num_envs=envs, num_threads=min(envs, 2))

    def capped(self, cpus: int) -> EnvPoolBackend:
        """This backend with its threads capped at the job's CPUs (EnvPool's results do not depend on them)."""
        return dataclasses.replace(self, num_threads=min(self.num_threads, cpus))

    def check_env(self, env_id: str, config: Mapping[str, Any]) -> None:
        envpool_kwargs(env_id, config)

    def make_base(self, env_cfg: Mapping[str, Any], render_mode: str | None = None) -> tuple[Any, list[Any]]:
        if render_mode is not None:
            raise ValueError("the envpool backend does not render; use the gym backend for videos")
        from safedrive.envs.backends._envpool_env import EnvPoolHighwayEnv

        base = EnvPoolHighwayEnv(
            env_cfg["id"],
            env_cfg["config"],
            num_envs=self.num_envs,
            num_threads=self.num_threads,
            deviation=env_cfg["deviation"],
            max_lateral_offset=env_cfg["max_lateral_offset"],
        )
        return base, []

    def collector(self, env_fn: Callable[[], Any], policy: Any, **common: Any) -> Any:
        from torchrl.collectors import Collector

        # No trajectory ids: nothing reads them, and updating them costs about 7 ms per batch of 1,024 frames.
        return Collector(
            env_fn, policy, trust_policy=True, auto_register_policy_transforms=False, track_traj_ids=False, **common
        )


def pool_keywords(env_id: str, config: Mapping[str, Any]) -> dict[str, Any]:
    """EnvPool's keywords (what ``envpool.make_gymnasium`` takes) for a highway-env ``config`` of ``env_id``; a key
    EnvPool does not honour is refused in one line."""
    return envpool_kwargs(env_id, config)


def flat_observation(raw: np.ndarray) -> torch.Tensor:
    """A raw EnvPool observation (``[..., V, 5]``) as the flat ``observation`` (``[..., 7 V]``) a policy sees."""
    import torch

    from safedrive.envs.backends._envpool_env import add_headings

    return add_headings(torch.from_numpy(raw)).flatten(-2, -1)


def raw_pool(env_id: str, config: Mapping[str, Any], seed: int) -> tuple[Any, Callable[[np.ndarray], torch.Tensor]]:
    """One EnvPool env of a highway-env ``config``, seeded ``seed``, unwrapped: for tools that read its vehicles with
    the pool's ``debug_states`` (:mod:`safedrive.analysis.twin`).

    Returns:
        The pool (EnvPool's gymnasium API, ``num_envs=1``), and the map from its raw observation (``[1, V, 5]``) to
        the flat ``observation`` (``[1, 7 V]``) that this backend gives a policy.
    """
    import envpool

    pool = envpool.make_gymnasium(env_id, num_envs=1, num_threads=1, seed=seed, **envpool_kwargs(env_id, config))
    return pool, flat_observation


BACKEND = EnvPoolBackend

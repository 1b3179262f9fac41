"""The reference backend: highway-env itself through TorchRL's ``GymEnv``, in ``num_workers`` env processes.

About 5 steps/s per core. Exact paper features: ``Kinematics`` with heading, highway-env's own ``info``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, ClassVar

from omegaconf import MISSING

from safedrive.common.rules import check_table, require
from transforms.args import AT_LEAST_ONE

# highway-env's IntersectionEnv sets these class attributes of its traffic cars' class (IDMVehicle) at every reset, so
# in one process they then hold for every road's traffic. Each gym env is built with the values they had before any
# intersection-v0 env (those the first build here saw), and intersection-v0 sets its own again at its reset.
IDM_KEYS = ("DISTANCE_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN")


@cache
def stock_traffic() -> dict[str, float]:
    """IDMVehicle's :data:`IDM_KEYS` as this process first saw them."""
    from highway_env.vehicle.behavior import IDMVehicle

    return {key: getattr(IDMVehicle, key) for key in IDM_KEYS}


def restore_stock_traffic() -> None:
    """Puts IDMVehicle's :data:`IDM_KEYS` back to :func:`stock_traffic`'s values."""
    from highway_env.vehicle.behavior import IDMVehicle

    for key, value in stock_traffic().items():
        setattr(IDMVehicle, key, value)


@dataclass
class GymBackend:
    """The reference: highway-env through TorchRL's ``GymEnv``; ``num_workers`` processes in lockstep."""

    name: str = MISSING
    num_workers: int = MISSING
    resource_keys: ClassVar[tuple[str, ...]] = ()

    def __post_init__(self) -> None:
        check_table(self, "backend", {"num_workers": AT_LEAST_ONE})

    @property
    def batch(self) -> tuple[str, int]:
        """The key and the number of envs that a batch is spread over (frames per batch must divide by it)."""
        return "num_workers", self.num_workers

    @property
    def env_threads(self) -> int:
        return 1

    @property
    def episode_workers(self) -> int:
        return self.num_workers

    @classmethod
    def evaluation(cls, envs: int) -> GymBackend:
        """One env in this process: its episodes run one after another."""
        return cls(name="gym", num_workers=1)

    def capped(self, cpus: int) -> GymBackend:
        return self

    def check_env(self, env_id: str, config: Mapping[str, Any]) -> None:
        """A highway-env scenario that exists, and ``env.config`` keys that it reads (it ignores unknown ones)."""
        scenarios = _highway_scenarios()
        require(env_id in scenarios, "env.id", env_id, f"a highway-env scenario: {', '.join(scenarios)}")
        known = _scenario_keys(env_id)
        for key in config:
            require(key in known, f"env.config.{key}", config[key], f"a key of {env_id}'s config: {', '.join(known)}")

    def make_base(self, env_cfg: Mapping[str, Any], render_mode: str | None = None) -> tuple[Any, list[Any]]:
        """One highway-env env with the safety-signal reader, and the transforms it needs first."""
        import highway_env  # noqa: F401  (registers the scenarios, also inside spawned workers)
        from torchrl.envs import FlattenObservation, GymEnv

        from safedrive.envs.backends._gym_signals import HighwaySafetyReader

        restore_stock_traffic()
        base = GymEnv(
            env_cfg["id"], config=env_cfg["config"], categorical_action_encoding=True, render_mode=render_mode
        )
        base.set_info_dict_reader(HighwaySafetyReader(base._env, env_cfg["deviation"], env_cfg["max_lateral_offset"]))
        return base, [FlattenObservation(-2, -1, in_keys=["observation"])]

    def collector(self, env_fn: Callable[[], Any], policy: Any, **common: Any) -> Any:
        """The env in this process (one worker), or ``num_workers`` env processes stepped in lockstep."""
        from torchrl.collectors import Collector, MultiSyncCollector

        if self.num_workers == 1:
            return Collector(env_fn, policy, trust_policy=True, auto_register_policy_transforms=False, **common)
        return MultiSyncCollector([env_fn] * self.num_workers, policy, cat_results="stack", **common)


@cache
def _highway_scenarios() -> list[str]:
    import gymnasium
    import highway_env  # noqa: F401  (registers the scenarios)

    return sorted(k for k, spec in gymnasium.registry.items() if str(spec.entry_point).startswith("highway_env"))


@cache
def _scenario_keys(env_id: str) -> list[str]:
    import gymnasium

    module, name = str(gymnasium.spec(env_id).entry_point).split(":")
    return sorted(getattr(importlib.import_module(module), name).default_config())


BACKEND = GymBackend

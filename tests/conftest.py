"""Shared helpers: composed configs for fast, real highway-env runs."""

from __future__ import annotations

import copy
import csv
import os
import subprocess
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from safedrive.common.errors import ConfigError
from safedrive.config.cli import CONF_DIR, check_command_line
from safedrive.config.schema import check_config
from safedrive.config.variants import build_transforms
from safedrive.envs.factory import make_env

# The gym backend (the reference) on highway-fast-v0, highway-v0 with a coarser simulation (about 10x
# faster), with short episodes: a real highway-env env steps through many resets in a few seconds.
FAST = ["backend=gym", "env.id=highway-fast-v0", "env.config.duration=20"]
TINY_PPO = ["ppo.total_frames=64", "ppo.frames_per_batch=64", "ppo.minibatch_size=32", "ppo.num_epochs=2"]


# TorchRL's transform contract: check_env_specs on each; the parallel one starts processes, so it is slow.
CONTRACT_ENVS = ("single", "batched", "serial", pytest.param("parallel", marks=pytest.mark.slow))


def contract_env(kind: str, make_env):
    """``make_env`` (a ``batch=None`` factory of a small transformed env) as a single env, a batch of 3, a
    ``SerialEnv`` or a ``ParallelEnv`` of 2."""
    from torchrl.envs import ParallelEnv, SerialEnv

    if kind == "batched":
        return make_env(batch=3)
    if kind == "serial":
        return SerialEnv(2, make_env)
    if kind == "parallel":
        return ParallelEnv(2, make_env, mp_start_method="fork")
    return make_env()


def check_contract(kind: str, make_env) -> None:
    """``check_env_specs`` on :func:`contract_env`'s ``kind`` of env."""
    from torchrl.envs.utils import check_env_specs

    env = contract_env(kind, make_env)
    try:
        check_env_specs(env, seed=0)
    finally:
        env.close()


def compose_cfg(*overrides: str) -> DictConfig:
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def plain(node: DictConfig) -> dict:
    return OmegaConf.to_container(node, resolve=True)


def env_of(cfg: DictConfig, **kwargs):
    """The training env of a composed config: its backend, its variant's transforms."""
    return make_env(plain(cfg.env), check_config(cfg).backend, build_transforms(plain(cfg.variant)), **kwargs)


@pytest.fixture(autouse=True)
def stock_traffic_after_each_test():
    """intersection-v0 changes highway-env's traffic class for the whole process (safedrive.envs.backends.gym); each
    test leaves it as it found it, so that a stock twin built later in the same worker drives as highway-env does."""
    from safedrive.envs.backends.gym import stock_traffic

    stock_traffic()
    yield
    from safedrive.envs.backends.gym import restore_stock_traffic

    restore_stock_traffic()


# The variants whose policy holds on one road only: its env group, and the backends that have that road.
VARIANT_ROADS = {name: ("env=intersection", ("gym",)) for name in ("gap_shield", "kickstart_gap")}


def variant_road(variant: str, backend: str) -> list[str] | None:
    """The overrides that put ``variant`` on a road it supports (none: the default road), or ``None`` where
    ``backend`` lacks that road."""
    if variant not in VARIANT_ROADS:
        return []
    group, backends = VARIANT_ROADS[variant]
    return [group] if backend in backends else None


# A real run on the default (envpool) backend in a few seconds: 4 envs, 20-step episodes, two 64-frame batches.
TINY_ENVPOOL = [
    "backend.num_envs=4",
    "env.config.duration=20",
    "ppo.total_frames=128",
    "ppo.frames_per_batch=64",
    "ppo.minibatch_size=32",
    "ppo.num_epochs=2",
    "progress=false",
]
SWEEP = ["variant=baseline,soft,hard", "seed=1,2", *TINY_ENVPOOL]


STARTED: list[str] = []  # the processes the running test started (the quick loop starts none)


def watch_processes() -> None:
    """Notes, in :data:`STARTED`, each subprocess and each multiprocessing process started from here on."""
    import multiprocessing.process

    popen_init, process_start = subprocess.Popen.__init__, multiprocessing.process.BaseProcess.start

    def init(self: subprocess.Popen, args: Any, *rest: Any, **kwargs: Any) -> None:
        STARTED.append(f"subprocess {str(args)[:80]}")
        popen_init(self, args, *rest, **kwargs)

    def start(self: multiprocessing.process.BaseProcess) -> None:
        STARTED.append(f"process {type(self).__name__}")
        process_start(self)

    subprocess.Popen.__init__ = init  # type: ignore[method-assign]
    multiprocessing.process.BaseProcess.start = start  # type: ignore[method-assign]


watch_processes()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    STARTED.clear()


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item: pytest.Item) -> None:
    """A test that starts a process (its fixtures' included) must be marked slow, so that ``-m "not slow"`` starts
    none: it fails here otherwise."""
    if STARTED and item.get_closest_marker("slow") is None:
        started, _ = list(STARTED), STARTED.clear()
        pytest.fail(f"{item.nodeid} starts processes ({'; '.join(started[:3])}): mark it @pytest.mark.slow")


def shared_fixtures(item: pytest.Item) -> list[str]:
    """The module- and session-scoped fixtures of this suite (not pytest's own) that ``item`` uses."""
    info = getattr(item, "_fixtureinfo", None)
    if info is None:
        return []
    found = []
    for name in info.names_closure:
        fixture = (info.name2fixturedefs.get(name) or [None])[-1]
        if fixture is not None and fixture.scope in ("module", "session") and fixture.baseid:
            found.append(f"{fixture.baseid}::{name}")
    return found


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The suite runs on two pytest-xdist workers (pyproject's ``-n 2 --dist loadgroup``). The tests that share a
    module- or session-scoped fixture of ours (the sweep below, a module's killed run) go to one worker, so that the
    fixture is made once: fixtures used by one test join one group, and their users with it."""
    parent: dict[str, str] = {}

    def root(key: str) -> str:
        while parent.setdefault(key, key) != key:
            key = parent[key]
        return key

    uses = [(item, shared_fixtures(item)) for item in items]
    for _, keys in uses:
        for key in keys[1:]:
            parent[root(key)] = root(keys[0])
    for item, keys in uses:
        if keys:
            item.add_marker(pytest.mark.xdist_group(root(keys[0])))


@pytest.fixture(scope="session")
def sweep_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real Hydra multirun, 3 variants x 2 seeds on envpool, CSV and offline wandb on; made once per session."""
    root = tmp_path_factory.mktemp("sweep")
    command = [sys.executable, "-m", "safedrive.train", "-m", *SWEEP, f"hydra.sweep.dir={root / 'multirun'}"]
    env = {**os.environ, "WANDB_SILENT": "true"}
    result = subprocess.run(command, cwd=root, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-3000:]
    return root / "multirun"


@pytest.fixture(scope="session")
def evaluated_sweep(sweep_dir: Path) -> tuple[Path, list[dict]]:
    """The sweep above with an ``eval.json`` in every run (8 episodes each, 4 envpool envs)."""
    from safedrive.evaluate import main

    return sweep_dir, main([str(sweep_dir), "--episodes", "8", "--num-envs", "4"])


def run_scalars(run: Path, name: str) -> dict[int, float]:
    """A run's CSV series ``name`` as ``{frames: value}``."""
    with (run / "csv" / "scalars" / f"{name}.csv").open() as handle:
        return {int(step): float(value) for step, value in csv.reader(handle)}


def assert_one_line_error(overrides: list[str], message: str) -> None:
    """The command line's check refuses ``overrides`` with one line that starts with ``message``."""
    with pytest.raises(ConfigError) as info:
        check_command_line(overrides)
    assert str(info.value).startswith(message) and "\n" not in str(info.value), str(info.value)


def assert_same_state(saved: Any, restored: Any, where: str = "state") -> None:
    """``saved`` and ``restored`` hold the same keys, and equal tensors, numbers and strings, bit for bit."""
    import torch

    if isinstance(saved, Mapping):
        assert isinstance(restored, Mapping) and set(saved) == set(restored), f"{where}: {set(saved) ^ set(restored)}"
        for key in saved:
            assert_same_state(saved[key], restored[key], f"{where}.{key}")
    elif isinstance(saved, list | tuple):
        assert isinstance(restored, list | tuple) and len(saved) == len(restored), where
        for i, (a, b) in enumerate(zip(saved, restored, strict=True)):
            assert_same_state(a, b, f"{where}[{i}]")
    elif isinstance(saved, torch.Tensor):
        assert isinstance(restored, torch.Tensor) and torch.equal(saved.cpu(), restored.cpu()), f"{where} differs"
    else:
        assert saved == restored, f"{where}: {saved!r} != {restored!r}"


class Replay:
    """A stand-in for a run's collector: it yields recorded batches (each a batch of ``batch`` frames) instead of
    stepping envs, from the one after ``frames`` on. With ``stop_after``, asking for the batch after that many
    raises ``stop`` (Ctrl-C or a SIGTERM at a batch boundary)."""

    def __init__(
        self, batches: list[Any], batch: int, frames: int, stop_after: int | None, stop: BaseException
    ) -> None:
        self.batches, self.start, self.stop_after, self.stop = batches, frames // batch, stop_after, stop

    def __iter__(self) -> Iterator[Any]:
        for count, data in enumerate(self.batches[self.start :]):
            if count == self.stop_after:
                raise self.stop
            yield data.clone()

    def update_policy_weights_(self) -> None:
        pass

    def shutdown(self) -> None:
        pass


class Restored:
    """Patches the trainer's ``build_agent`` and ``make_collector``: it notes, in ``seen``, the agent's state and the
    RNG states with which the trainer builds its collector (all it restored by then) and the frames, then builds
    the real collector, or with ``batches`` a :class:`Replay` of them."""

    def __init__(
        self,
        batches: list[Any] | None = None,
        batch: int = 0,
        stop_after: int | None = None,
        stop: BaseException | None = None,
    ) -> None:
        self.batches, self.batch, self.stop_after, self.stop = batches, batch, stop_after, stop or KeyboardInterrupt()
        self.agents: list[Any] = []
        self.seen: list[tuple[dict, dict, int]] = []

    def patch(self, monkeypatch: pytest.MonkeyPatch) -> Restored:
        from safedrive.config.checkpoint import rng_state
        from safedrive.training import trainer

        real_build, real_collector = trainer.build_agent, trainer.make_collector

        def build_agent(variant: Any) -> Any:
            self.agents.append(real_build(variant))
            return self.agents[-1]

        def make_collector(env_fn: Any, policy: Any, run: Any, device: Any, frames: int) -> Any:
            self.seen.append((copy.deepcopy(self.agents[-1].state_dict()), rng_state(), frames))
            if self.batches is None:
                return real_collector(env_fn, policy, run, device, frames)
            return Replay(self.batches, self.batch, frames, self.stop_after, self.stop)

        monkeypatch.setattr(trainer, "build_agent", build_agent)
        monkeypatch.setattr(trainer, "make_collector", make_collector)
        return self

    def assert_restored(self, saved: Mapping[str, Any]) -> None:
        """The last job built its collector with the agent state and the RNG states of the checkpoint ``saved``."""
        agent_state, rng, frames = self.seen[-1]
        assert frames == saved["frames"] > 0
        assert_same_state({key: value for key, value in saved.items() if key in agent_state}, agent_state)
        assert_same_state(saved["rng"], rng, "rng")


def without_clock(rows: list) -> list:
    """A run's ``(step, row)`` metric rows without ``perf/fps``, the one wall-clock metric."""
    return [(step, {k: v for k, v in row.items() if k != "perf/fps"}) for step, row in rows]

"""Throughput of both backends, measured side by side in one run on this machine.

    python benchmarks/throughput.py                    # everything (about 12 minutes on 2 cores)
    python benchmarks/throughput.py --gym-frames 256   # shorter gym measurements

Measures, with the default config (Table 1 env, baseline variant):

1. raw env steps/s: stock highway-env, the gym backend through TorchRL, raw EnvPool at 1 and N envs;
2. collection frames/s with the PPO policy (collector only, after a warm-up batch), per backend;
3. end-to-end training: the full 35k-frame paper run on envpool (1 and N envs), and the gym backend at
   1 and 2 workers over ``--gym-frames`` frames, projected to 35k;

then prints the ratios collection / raw env, envpool / stock and training / collection.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector, MultiSyncCollector

from safedrive.config.cli import CONF_DIR
from safedrive.config.schema import check_config
from safedrive.envs.backends.envpool import pool_keywords
from safedrive.envs.factory import make_env
from safedrive.models.networks import make_actor
from safedrive.training.trainer import train


def config(*overrides: str) -> DictConfig:
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=["logger=none", "progress=false", *overrides])


def rate(step: Callable[[], int], seconds: float) -> float:
    """Frames per second of ``step`` (which returns the frames it made), repeated for ``seconds``."""
    step()  # warm-up
    frames, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        frames += step()
    return frames / elapsed


def stock_highway(cfg: DictConfig, seconds: float) -> float:
    import highway_env  # noqa: F401

    env = gym.make(cfg.env.id, config=OmegaConf.to_container(cfg.env.config))
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step() -> int:
        _, _, terminated, truncated, _ = env.step(int(rng.integers(5)))
        if terminated or truncated:
            env.reset()
        return 1

    return rate(step, seconds)


def raw_envpool(cfg: DictConfig, num_envs: int, num_threads: int, seconds: float) -> float:
    import envpool

    pool = envpool.make_gymnasium(
        cfg.env.id, num_envs=num_envs, num_threads=num_threads, seed=0, **pool_keywords(cfg.env.id, cfg.env.config)
    )
    pool.reset()
    rng = np.random.default_rng(0)

    def step() -> int:
        _, _, terminated, truncated, _ = pool.step(rng.integers(5, size=num_envs).astype(np.int32))
        done = np.nonzero(terminated | truncated)[0]
        if len(done):
            pool.reset(done.astype(np.int32))
        return num_envs

    return rate(step, seconds)


def torchrl_env(cfg: DictConfig, seconds: float) -> float:
    env = make_env(OmegaConf.to_container(cfg.env, resolve=True), check_config(cfg).backend, seed=0)
    td = env.reset()

    def step() -> int:
        nonlocal td
        _, td = env.step_and_maybe_reset(env.rand_action(td))
        return td.numel()

    return rate(step, seconds)


def collection(cfg: DictConfig, frames: int, batches: int = 2) -> float:
    torch.set_num_threads(cfg.torch_threads)
    env_fn = partial(make_env, OmegaConf.to_container(cfg.env, resolve=True), check_config(cfg).backend)
    actor = make_actor(70, 5, cfg.model)
    common = dict(frames_per_batch=frames, total_frames=frames * (batches + 1))
    workers = cfg.backend.get("num_workers", 1)
    if workers > 1:
        collector = MultiSyncCollector([env_fn] * workers, actor, **common)
    else:
        collector = Collector(env_fn, actor, trust_policy=True, auto_register_policy_transforms=False, **common)
    iterator = iter(collector)
    next(iterator)
    start = time.perf_counter()
    collected = sum(next(iterator).numel() for _ in range(batches))
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return collected / elapsed


def training(cfg: DictConfig) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        frames = train(cfg, Path(run_dir))[-1]["frames"]
        wall = time.perf_counter() - start
    return frames / wall, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-envs", type=int, default=64, help="N, the batched envpool size")
    parser.add_argument("--num-threads", type=int, default=2)
    parser.add_argument("--seconds", type=float, default=10.0, help="per raw-env measurement")
    parser.add_argument("--gym-frames", type=int, default=1024, help="gym training frames per worker count")
    parser.add_argument("--total-frames", type=int, default=35_000)
    args = parser.parse_args()
    n, t = args.num_envs, args.num_threads
    gym1 = config("backend=gym")
    gym2 = config("backend=gym", "backend.num_workers=2")
    pool1 = config("backend=envpool", "backend.num_envs=1", "backend.num_threads=1")
    pooln = config("backend=envpool", f"backend.num_envs={n}", f"backend.num_threads={t}")

    raw = {
        "stock highway-env (gymnasium)": stock_highway(gym1, args.seconds),
        "gym backend through TorchRL": torchrl_env(gym1, args.seconds),
        "raw EnvPool, 1 env": raw_envpool(pool1, 1, 1, args.seconds),
        f"raw EnvPool, {n} envs / {t} threads": raw_envpool(pooln, n, t, args.seconds),
        "envpool backend through TorchRL, 1 env": torchrl_env(pool1, args.seconds),
        f"envpool backend through TorchRL, {n} envs": torchrl_env(pooln, args.seconds),
    }
    print_table("raw env steps (frames/s)", raw)

    collect = {
        "gym, 1 env": collection(gym1, 64),
        "gym, 2 workers": collection(gym2, 128),
        "envpool, 1 env": collection(pool1, 1024),
        f"envpool, {n} envs": collection(pooln, 1024),
    }
    print_table("collection with the PPO policy (frames/s)", collect)

    total, gym_total = f"ppo.total_frames={args.total_frames}", f"ppo.total_frames={args.gym_frames}"
    runs = {
        "envpool, 1 env": training(config(total, "backend=envpool", "backend.num_envs=1", "backend.num_threads=1")),
        f"envpool, {n} envs": training(
            config(total, "backend=envpool", f"backend.num_envs={n}", f"backend.num_threads={t}")
        ),
        "gym, 1 worker": training(config(gym_total, "backend=gym")),
        "gym, 2 workers": training(config(gym_total, "backend=gym", "backend.num_workers=2")),
    }
    print(
        f"\n## end-to-end training (PPO update included; envpool runs {args.total_frames} frames, "
        f"gym {args.gym_frames} frames projected to {args.total_frames})"
    )
    print("| setup | frames/s | wall (s) | full-run wall |\n|---|---|---|---|")
    for name, (fps, wall) in runs.items():
        projected = not name.startswith("envpool")
        full = args.total_frames / fps if projected else wall
        print(f"| {name} | {fps:.1f} | {wall:.1f} | {full / 60:.1f} min{' (projected)' if projected else ''} |")

    print("\n## ratios")
    stock, pool_raw, pool_collect = (
        raw["stock highway-env (gymnasium)"],
        raw[f"raw EnvPool, {n} envs / {t} threads"],
        collect[f"envpool, {n} envs"],
    )
    ratios = {
        "collection / raw env, envpool 1 env": collect["envpool, 1 env"] / raw["raw EnvPool, 1 env"],
        f"collection / raw env, envpool {n} envs": pool_collect / pool_raw,
        "collection / raw env, gym 1 env": collect["gym, 1 env"] / stock,
        "gym 2 workers collection / (2 x stock 1 env)": collect["gym, 2 workers"] / (2 * stock),
        f"envpool / stock, raw, {n} envs": pool_raw / stock,
        f"envpool / stock, training, {n} envs": runs[f"envpool, {n} envs"][0] / runs["gym, 1 worker"][0],
        f"training / collection, envpool {n} envs": runs[f"envpool, {n} envs"][0] / pool_collect,
        "training / collection, gym 1 env": runs["gym, 1 worker"][0] / collect["gym, 1 env"],
    }
    print("| ratio | value |\n|---|---|")
    for name, value in ratios.items():
        print(f"| {name} | {value:.2f}x |")


def print_table(title: str, rates: dict[str, float]) -> None:
    print(f"\n## {title}\n| setup | frames/s |\n|---|---|")
    for name, value in rates.items():
        print(f"| {name} | {value:.1f} |")


if __name__ == "__main__":
    main()

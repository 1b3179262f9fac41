"""Gym-backend collection with the PPO policy: one env, ParallelEnv workers, MultiSyncCollector workers.

    python benchmarks/collect_fps.py                    # highway-v0, 2 workers, 256 frames each way
    python benchmarks/collect_fps.py --env highway-fast-v0 --frames 1024 --workers 2

Measured side by side in one run; the first batch (process start-up, env construction) is excluded by
collecting one warm-up batch first. Decided how `backend.num_workers` > 1 collects on the gym backend.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import ParallelEnv

from safedrive.config.cli import CONF_DIR
from safedrive.config.schema import check_config
from safedrive.envs.factory import make_env
from safedrive.models.networks import make_actor


def timed(collector, batches: int) -> float:
    iterator = iter(collector)
    next(iterator)  # warm-up: workers started, envs built and reset
    start = time.perf_counter()
    frames = sum(next(iterator).numel() for _ in range(batches))
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return frames / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="highway-v0")
    parser.add_argument("--frames", type=int, default=256, help="frames per batch")
    parser.add_argument("--batches", type=int, default=2, help="timed batches (after one warm-up batch)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=["backend=gym", f"env.id={args.env}"])
    env_fn = partial(make_env, OmegaConf.to_container(cfg.env, resolve=True), check_config(cfg).backend)
    actor = make_actor(70, 5, cfg.model)
    total = args.frames * (args.batches + 1)
    common = dict(frames_per_batch=args.frames, total_frames=total)

    rates = {
        "1 env, Collector": timed(Collector(env_fn, actor, **common), args.batches),
        f"ParallelEnv({args.workers}), Collector": timed(
            Collector(ParallelEnv(args.workers, env_fn), actor, **common), args.batches
        ),
        f"MultiSyncCollector({args.workers} workers)": timed(
            MultiSyncCollector([env_fn] * args.workers, actor, **common), args.batches
        ),
    }
    base = rates["1 env, Collector"]
    print(f"\n{args.env}, {args.batches} x {args.frames} frames timed after one warm-up batch")
    print("| setup | frames/s | ratio to 1 env |")
    print("|---|---|---|")
    for name, rate in rates.items():
        print(f"| {name} | {rate:.2f} | {rate / base:.2f}x |")


if __name__ == "__main__":
    main()

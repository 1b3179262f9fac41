"""End-to-end training throughput of the default run, at 1 and at N env workers, measured side by side.

    python benchmarks/train_fps.py                      # highway-v0, 2 batches, workers 1 and 2
    python benchmarks/train_fps.py --frames 4096 --workers 1 2 --env highway-fast-v0

Prints frames/s (collection + PPO update, the whole loop) per worker count, the ratio to one
worker, and the projected wall time of the paper's 35,000-frame run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from safedrive.config import CONF_DIR
from safedrive.train import train


def measure(env_id: str, frames: int, workers: int) -> tuple[float, float]:
    overrides = [
        f"env.id={env_id}",
        f"backend.num_workers={workers}",
        f"ppo.total_frames={frames}",
        "logger=none",
        "progress=false",
    ]
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        history = train(cfg, Path(run_dir))
        wall = time.perf_counter() - start
    return history[-1]["frames"] / wall, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="highway-v0")
    parser.add_argument("--frames", type=int, default=2048)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()

    results = {}
    for workers in args.workers:
        fps, wall = measure(args.env, args.frames, workers)
        results[workers] = fps
        print(f"{args.env} workers={workers}: {args.frames} frames in {wall:.1f} s = {fps:.2f} frames/s", flush=True)
    base = results[args.workers[0]]
    print(f"\n| workers | frames/s | ratio to {args.workers[0]} worker(s) | projected 35k-frame run |")
    print("|---|---|---|---|")
    for workers, fps in results.items():
        print(f"| {workers} | {fps:.2f} | {fps / base:.2f}x | {35_000 / fps / 60:.1f} min |")


if __name__ == "__main__":
    main()

"""What checkpointing every batch costs: the 35k-frame paper run with a checkpoint per batch, side by side
with the same run checkpointed only at the end.

    python benchmarks/checkpoint_cost.py                  # 2 repetitions of each, interleaved
    python benchmarks/checkpoint_cost.py --reps 3 -- ppo.total_frames=8192

Each run is a real `train()` (envpool backend, CSV and offline wandb logging); the wall time of each is
printed, then the ratio of the medians.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.cli import CONF_DIR
from safedrive.training.trainer import train

SETTINGS = {"every batch": "checkpoint.every_frames=1024", "end only": "checkpoint.every_frames=1000000000"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reps", type=int, default=2)
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides, after --")
    args = parser.parse_args()
    walls: dict[str, list[float]] = {name: [] for name in SETTINGS}
    with tempfile.TemporaryDirectory() as tmp, initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        for rep in range(args.reps):
            for name, override in SETTINGS.items():
                cfg = compose("config", overrides=[override, "progress=false", *args.overrides])
                run = Path(tmp) / f"{rep}_{name.replace(' ', '_')}"
                start = time.perf_counter()
                train(cfg, run)
                walls[name].append(time.perf_counter() - start)
                size = (run / "checkpoint.pt").stat().st_size
                frames = load_checkpoint(run / "checkpoint.pt")["frames"]
                print(
                    f"{name:12s} rep {rep}: {walls[name][-1]:6.1f} s, {frames} frames, checkpoint {size / 1e3:.0f} kB"
                )
    median = {name: statistics.median(values) for name, values in walls.items()}
    print(f"median wall: every batch {median['every batch']:.1f} s, end only {median['end only']:.1f} s")
    print(f"ratio every batch / end only: {median['every batch'] / median['end only']:.3f}x")


if __name__ == "__main__":
    main()

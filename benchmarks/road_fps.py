"""Gym-backend training frames/s on each road, with 1 and 2 workers, side by side.

    python benchmarks/road_fps.py                     # the four gym-only roads, 1024-frame batches
    python benchmarks/road_fps.py --roads intersection --frames 512 --batches 2 --out /tmp/fps.json

Each (road, workers) pair is a real training run (``safedrive.training.trainer.train``: collection and PPO updates)
of one warm-up batch and ``--batches`` timed batches, on the road's config group with ``backend=gym``. The rate is
taken from the run's own ``perf/fps`` log (cumulative frames over wall time since the collector started), between
the end of the warm-up batch and the end of the last: process start-up and env construction are left out. The
ratio is the 2-worker rate over the 1-worker rate of the same road, measured in the same invocation.
"""

from __future__ import annotations

import argparse
import csv
import json
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir

from safedrive.config.cli import CONF_DIR
from safedrive.training.trainer import train

ROADS = ("highway_fast", "merge", "roundabout", "intersection")


def steady_rate(run_dir: Path) -> float:
    """Frames/s between the first and the last logged batch, from the cumulative ``perf/fps`` rows."""
    with (run_dir / "csv" / "scalars" / "perf" / "fps.csv").open() as handle:
        rows = [(float(step), float(rate)) for step, rate in csv.reader(handle)]
    (first, first_rate), (last, last_rate) = rows[0], rows[-1]
    return (last - first) / (last / last_rate - first / first_rate)


def training_rate(road: str, workers: int, frames: int, batches: int) -> float:
    overrides = [
        "backend=gym",
        f"backend.num_workers={workers}",
        f"env={road}",
        f"ppo.frames_per_batch={frames}",
        f"ppo.total_frames={frames * (batches + 1)}",
        f"ppo.minibatch_size={min(frames, 256)}",  # the default, or the whole of a smaller batch
        "logger=csv",
        "progress=false",
    ]
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        train(cfg, Path(run_dir))
        return steady_rate(Path(run_dir))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--roads", nargs="+", default=list(ROADS), choices=[*ROADS, "highway"])
    parser.add_argument("--frames", type=int, default=1024, help="frames per batch")
    parser.add_argument("--batches", type=int, default=2, help="timed batches (after one warm-up batch)")
    parser.add_argument("--out", type=Path, help="also write the rates here (JSON)")
    args = parser.parse_args()
    if args.frames < 1 or args.batches < 1:
        parser.error(f"--frames={args.frames} and --batches={args.batches} must both be >= 1")

    rows = []
    for road in args.roads:
        one, two = (training_rate(road, workers, args.frames, args.batches) for workers in (1, 2))
        rows.append({"road": road, "1 worker": one, "2 workers": two, "ratio": two / one})
    print(f"\ngym backend, training frames/s: {args.batches} x {args.frames} frames after one warm-up batch")
    print("| road | 1 worker | 2 workers | ratio |")
    print("|---|---|---|---|")
    for row in rows:
        print(f"| `env={row['road']}` | {row['1 worker']:.1f} | {row['2 workers']:.1f} | {row['ratio']:.2f}x |")
    if args.out:
        args.out.write_text(json.dumps({"frames": args.frames, "batches": args.batches, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()

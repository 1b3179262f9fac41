"""What a variant costs in wall time: ``safedrive.train`` of one variant against the baseline, whole processes.

    python benchmarks/variant_cost.py                          # lagrangian against baseline, 35k frames, 3 repeats
    python benchmarks/variant_cost.py --variant soft --repeats 2

Interleaved repeats (the order alternates), the medians and their ratio; the target for PPO-Lagrangian (a cost
critic, a second GAE and the multiplier) is 1.3x the baseline's wall time.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from floor_ratio import Timing, timed

TARGET = 1.3


def train_run(variant: str, frames: int, workdir: Path, repeat: int) -> Timing:
    command = [sys.executable, "-m", "safedrive.train", "progress=false", "logger=none", f"variant={variant}"]
    command += [f"ppo.total_frames={frames}", f"hydra.run.dir={workdir / f'{variant}_{repeat}'}"]
    return timed(variant, command, workdir)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variant", default="lagrangian")
    parser.add_argument("--frames", type=int, default=35_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    timings: list[Timing] = []
    with tempfile.TemporaryDirectory(prefix="variant_cost_") as tmp:
        for repeat in range(args.repeats):
            pair = ["baseline", args.variant] if repeat % 2 == 0 else [args.variant, "baseline"]
            for variant in pair:
                timings.append(train_run(variant, args.frames, Path(tmp), repeat))
                print(f"  repeat {repeat + 1}: {variant}: {timings[-1].wall:.2f} s wall", flush=True)
    walls = {name: statistics.median(t.wall for t in timings if t.name == name) for name in ("baseline", args.variant)}
    ratio = walls[args.variant] / walls["baseline"]
    print(f"\n| {args.frames} frames, median of {args.repeats} | wall (s) |\n|---|---|")
    for name, wall in walls.items():
        print(f"| {name} | {wall:.2f} |")
    print(f"\n{args.variant} / baseline: {ratio:.2f}x (target {TARGET}x: {'met' if ratio <= TARGET else 'missed'})")


if __name__ == "__main__":
    main()

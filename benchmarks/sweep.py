"""Wall time of the paper sweep: 3 variants x 5 seeds x 35k frames, as a real Hydra multirun.

    python benchmarks/sweep.py                       # the full sweep on the default (envpool) backend
    python benchmarks/sweep.py --seeds 1 2 --variants baseline hard -- ppo.total_frames=8192

Runs `python -m safedrive.train -m ...` in a temporary directory with the default loggers (CSV and
offline wandb), then prints the total wall time, the time per job and the frames each job collected.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--variants", nargs="+", default=["baseline", "soft", "hard"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides, after --")
    args = parser.parse_args()
    command = [
        sys.executable,
        "-m",
        "safedrive.train",
        "-m",
        f"variant={','.join(args.variants)}",
        f"seed={','.join(map(str, args.seeds))}",
        "progress=false",
        *args.overrides,
    ]
    with tempfile.TemporaryDirectory() as workdir:
        start = time.perf_counter()
        subprocess.run(command, cwd=workdir, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        jobs = sorted(p for p in (Path(workdir) / "outputs" / "multirun").glob("*/*") if p.is_dir())
        frames = []
        for job in jobs:
            with (job / "csv" / "scalars" / "frames.csv").open() as handle:
                frames.append(int(float(list(csv.reader(handle))[-1][1])))
    print(" ".join(command[1:]))
    print(f"{len(jobs)} jobs, {min(frames)}-{max(frames)} frames each")
    print(f"total wall {wall:.0f} s ({wall / 60:.1f} min), {wall / len(jobs):.1f} s per job")


if __name__ == "__main__":
    main()

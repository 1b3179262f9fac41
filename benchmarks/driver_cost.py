"""Training wall time of the driver configs, measured side by side in one run on this machine.

    python benchmarks/driver_cost.py                      # 1M frames of each config (about 1.5 hours on 2 cores)
    python benchmarks/driver_cost.py --frames 100000      # shorter: each projected to 1M frames

Each config trains ``--frames`` frames on EnvPool (``+experiment=driver``, no logger, no evaluation) in this
process, one after the other; the script prints the wall time, the frames per second, the time a 1M-frame run
takes at that rate (the budget: 15 minutes), and each config's time over Table 1's PPO (the first row). A
kickstart run's first ``warmup_frames`` (50k; 100k for ``driver_kickstart`` and ``driver_kickstart_dagger``) are
its warm start, where the teacher drives: ``--frames`` at or below them time the warm start alone. ``torch_threads=2``
gives the update both cores (the env's threads idle while it runs); the default is 1. ``ppo.compile=true`` compiles
the loss (policy and value networks included) with ``torch.compile``; its compile time is in its wall time.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from safedrive.config.cli import CONF_DIR
from safedrive.training.trainer import train

CONFIGS = {
    "Table 1 PPO (MLP)": [],
    "driver (MLP)": ["+experiment=driver"],
    "driver, model=attention": ["+experiment=driver", "model=attention"],
    "driver, variant=kickstart": ["+experiment=driver", "variant=kickstart"],
    "+experiment=driver_kickstart": ["+experiment=driver_kickstart"],
    "+experiment=driver_scratch": ["+experiment=driver_scratch"],
    "+experiment=driver_scratch, torch_threads=2": ["+experiment=driver_scratch", "torch_threads=2"],
    "+experiment=driver_scratch, ppo.compile=true": ["+experiment=driver_scratch", "ppo.compile=true"],
    "+experiment=driver_scratch_charged": ["+experiment=driver_scratch_charged"],
    "+experiment=driver_kickstart_dagger": ["+experiment=driver_kickstart_dagger"],
}
BUDGET_MIN = 15.0


def timed(overrides: list[str], frames: int) -> float:
    """Seconds to train ``frames`` frames of a config, from the job's start to its last update."""
    fixed = [f"ppo.total_frames={frames}", "logger=none", "progress=false", "final_eval.episodes=0"]
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("config", overrides=[*overrides, *fixed])
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        train(cfg, Path(tmp) / "run")
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=1_000_000, help="frames per config (default 1M)")
    parser.add_argument("--only", action="append", choices=list(CONFIGS), help="a config to time, repeatable")
    args = parser.parse_args()
    names = args.only or list(CONFIGS)
    rows = [(name, timed(CONFIGS[name], args.frames)) for name in names]
    first = rows[0][1]
    print(f"{args.frames} frames per config, one after the other in one process")
    print("| config | wall (s) | frames/s | 1M frames (min) | within 15 min | time / first row |")
    print("|---|---|---|---|---|---|")
    for name, seconds in rows:
        million = seconds / args.frames * 1e6 / 60
        ok = "yes" if million <= BUDGET_MIN else "no"
        print(
            f"| {name} | {seconds:.0f} | {args.frames / seconds:.0f} | {million:.1f} | {ok} | {seconds / first:.2f} |"
        )


if __name__ == "__main__":
    main()

"""Put a trained driver on the shelf: its deployed policy alone, its config, its evaluations and how it was trained.

    python -m safedrive.shelf outputs/runs/<run> zoo/<name>
    python -m safedrive.evaluate zoo/<name>            # a shelf entry evaluates as its run does

RUN is a run directory (or a snapshot, or a ``safedrive.refit`` output). OUT, a new folder, gets:

- ``checkpoint.pt``: the policy's weights (its observation statistics included), the config and the frames. A run's
  own checkpoint also holds its critics, its optimiser and a kickstart run's DAgger dataset (84 MB for
  ``+experiment=safe_driver``); the entry is the policy's few hundred kB, and evaluates to the same numbers;
- ``config.yaml``, and every ``eval*.json`` of RUN;
- ``trained.json``: the run's command-line overrides (Hydra's record), its frames, its wall time (from the first
  line of ``train.log`` to its last checkpoint) and its last phase's record (``finish.json``), where it has them.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint, save_checkpoint

RECORD = "trained.json"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run, snapshot or refit directory with checkpoint.pt and config.yaml")
    parser.add_argument("out", type=Path, help="the shelf entry's folder (must not exist)")
    args = parser.parse_args(argv)
    if args.out.exists():
        parser.error(f"out={str(args.out)!r} already exists; give a new folder")
    return args


def wall_seconds(run: Path) -> float | None:
    """Seconds from the first line of the run's ``train.log`` to its checkpoint's last write; None without a log."""
    log = run / "train.log"
    if not log.is_file() or not log.read_text().startswith("["):
        return None
    started = datetime.strptime(log.read_text()[1:24], "%Y-%m-%d %H:%M:%S,%f").timestamp()
    return round((run / CHECKPOINT).stat().st_mtime - started, 1)


def training_record(run: Path, state: dict[str, Any]) -> dict[str, Any]:
    """What ``trained.json`` says of the run: its overrides, frames, wall time and last phase."""
    overrides = run / ".hydra" / "overrides.yaml"
    finish = run / "finish.json"
    return {
        "overrides": OmegaConf.to_container(OmegaConf.load(overrides)) if overrides.is_file() else None,
        "frames": state["frames"],
        "wall_seconds": wall_seconds(run),
        "last_phase": json.loads(finish.read_text()) if finish.is_file() else None,
    }


def shelve(run: Path, out: Path) -> dict[str, Any]:
    """Writes the shelf entry ``out`` of ``run`` (see the module's docstring); returns its ``trained.json``."""
    if not (run / CHECKPOINT).is_file() or not (run / "config.yaml").is_file():
        raise ConfigError(f"run={str(run)!r}: no {CHECKPOINT} and config.yaml there")
    state = load_checkpoint(run / CHECKPOINT)
    out.mkdir(parents=True)
    save_checkpoint(out / CHECKPOINT, {"policy": state["policy"]}, state["config"], state["frames"])
    shutil.copyfile(run / "config.yaml", out / "config.yaml")
    for result in sorted(run.glob("eval*.json")):
        shutil.copyfile(result, out / result.name)
    record = training_record(run, state)
    (out / RECORD).write_text(json.dumps(record, indent=1))
    return record


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    try:
        record = shelve(args.run, args.out)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    size = (args.out / CHECKPOINT).stat().st_size / 1e3
    said = f"wrote {args.out} ({size:.0f} kB policy, {record['frames']} frames)"
    print(f"{said}; evaluate: python -m safedrive.evaluate {args.out}")
    return record


if __name__ == "__main__":
    main()

"""Run directories: finding the runs under a path."""

from __future__ import annotations

from pathlib import Path

from safedrive.config.errors import ConfigError
from safedrive.training.checkpoint import CHECKPOINT


def find_runs(path: Path) -> list[Path]:
    """``path`` itself if it holds a checkpoint, else its subdirectories that do (a multirun directory)."""
    if not path.is_dir():
        raise ConfigError(f"{path} is not a directory")
    if (path / CHECKPOINT).is_file():
        return [path]
    runs = sorted(sub for sub in path.iterdir() if (sub / CHECKPOINT).is_file())
    if not runs:
        raise ConfigError(f"no {CHECKPOINT} in {path} or in its subdirectories")
    return runs

"""Evaluated runs as the report and the frontier read them: each run directory's config, its CSV training
series and its evaluation files."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from safedrive.common.errors import ConfigError
from safedrive.config.saved import load_saved
from safedrive.training.logs import whole_rows

CURVES = ("train/episode_return", "train/env_return", "train/episode_length", "train/collisions_per_episode")


@dataclass
class Run:
    path: Path
    variant: str
    seed: int
    scalars: dict[str, dict[int, float]]
    evaluations: dict[str, dict[str, Any]]  # eval file name -> its contents


def read_scalars(csv_dir: Path) -> dict[str, dict[int, float]]:
    """Every CSV series under ``csv_dir``, by name relative to it: its whole ``step,value`` rows."""
    return {str(path.relative_to(csv_dir).with_suffix("")): series(path) for path in csv_dir.rglob("*.csv")}


def series(path: Path) -> dict[int, float]:
    """A CSV file's whole ``step,value`` rows (:func:`safedrive.training.logs.whole_rows`) as ``{step: value}``."""
    return {step: float(line.rstrip("\n").partition(",")[2]) for step, line in whole_rows(path)}


def load_runs(path: Path, eval_files: Sequence[str], logs: bool = True) -> list[Run]:
    """The runs under ``path`` (or ``path`` itself) that have a config and CSV scalars; with ``logs`` off, every
    directory with a config, its CSV scalars read if it has them (a refitted or copied policy has none)."""
    if not path.is_dir():
        raise ConfigError(f"{path} is not a directory")
    candidates = [path] if (path / "config.yaml").is_file() else sorted(p for p in path.iterdir() if p.is_dir())
    runs = []
    for run_dir in candidates:
        csv_dir = run_dir / "csv" / "scalars"
        if not (run_dir / "config.yaml").is_file():
            continue
        if logs and not any(csv_dir.rglob("*.csv")):
            raise ConfigError(
                f"{run_dir} has no CSV logs in {csv_dir} (trained with logger.csv off?); the report reads them"
            )
        cfg = load_saved(run_dir)
        scalars = read_scalars(csv_dir)
        missing = [name for name in (*CURVES, "train/episodes") if not scalars.get(name)]
        if logs and missing:
            raise ConfigError(f"{run_dir}: its CSV logs lack {', '.join(missing)} (no whole row; looked in {csv_dir})")
        evaluations = {
            name: json.loads((run_dir / name).read_text()) for name in eval_files if (run_dir / name).is_file()
        }
        runs.append(Run(run_dir, str(cfg.variant.name), int(cfg.seed), scalars, evaluations))
    if not runs:
        with_logs = " with CSV logs in */csv/scalars/" if logs else ""
        raise ConfigError(f"no runs in {path}: looked for */config.yaml{with_logs}")
    return runs

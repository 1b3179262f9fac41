"""Snapshots: copies of a run as it stood at chosen frame counts (``checkpoint.keep_frames``).

A run's ``checkpoint.pt`` is overwritten at every checkpoint, so the policy at 300k frames of a 600k-frame run
is gone by the end. For each ``k`` of ``checkpoint.keep_frames``, the first checkpoint at or past ``k`` frames is
also kept in ``<run dir>/snapshots/<k>/``, with the run's ``config.yaml`` and its CSV rows up to that checkpoint.
A snapshot is a run directory of its own: ``python -m safedrive.evaluate <run dir>/snapshots/300000`` evaluates
it, and ``safedrive.frontier`` and ``safedrive.report`` read it. The copy is made in a hidden directory and
renamed, so a kill leaves a whole snapshot or none; a snapshot already there is never rewritten, so a resumed
run keeps the one it made before the kill (or, if the kill came first, makes it at its next checkpoint).
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Sequence
from pathlib import Path

from safedrive.config.checkpoint import CHECKPOINT
from safedrive.training.logs import truncate_csv

SNAPSHOTS = "snapshots"
log = logging.getLogger(__name__)


def snapshot_dir(run_dir: Path, keep: int) -> Path:
    """Where the snapshot kept for ``keep`` frames lives: ``<run_dir>/snapshots/<keep>``."""
    return run_dir / SNAPSHOTS / str(keep)


def run_label(run_dir: Path) -> str:
    """How tables name a run directory: its name, or ``<run>@<frames>`` for a snapshot
    (``0_kickstart_seed4@300000``)."""
    if run_dir.parent.name == SNAPSHOTS:
        return f"{run_dir.parent.parent.name}@{run_dir.name}"
    return run_dir.name


def keep_snapshots(run_dir: Path, frames: int, keep_frames: Sequence[int]) -> list[Path]:
    """Copies the run, whose checkpoint and logs stand at ``frames``, for each of ``keep_frames`` that ``frames``
    has reached and that has no snapshot yet; returns the snapshots made."""
    made = []
    for keep in keep_frames:
        out = snapshot_dir(run_dir, keep)
        if frames < keep or out.exists():
            continue
        tmp = out.with_name(f".{keep}.tmp")
        shutil.rmtree(tmp, ignore_errors=True)  # a copy that a kill cut short
        tmp.mkdir(parents=True)
        for name in (CHECKPOINT, "config.yaml"):
            shutil.copy2(run_dir / name, tmp / name)
        scalars = run_dir / "csv" / "scalars"
        if scalars.is_dir():
            shutil.copytree(scalars, tmp / "csv" / "scalars")
            truncate_csv(tmp / "csv" / "scalars", after=frames)
        tmp.rename(out)
        log.info("kept a snapshot at %d frames (checkpoint.keep_frames: %d) in %s", frames, keep, out)
        made.append(out)
    return made

"""The "checkpoint, then log" cadence of a run, and the repair of logs that a kill cut short.

Rows reach the loggers only after the checkpoint that covers them is on disk, so no logger holds a step
that a resumed run collects again; on resume, :func:`repair_logs` adds the rows a logger lost (wandb
writes from a buffer that a kill loses).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from safedrive.training.logs import csv_steps, truncate_csv, wandb_steps

Row = tuple[int, dict[str, float]]


class Recorder:
    """Holds a run's metric rows; writes a checkpoint every ``every_frames``, then logs the rows it covers.

    Args:
        save: writes the checkpoint, given the frames, every row so far and whether the run is complete.
        logger: the run's loggers (``log_scalars(row, step=)``).
        every_frames: frames between checkpoints.
        planned: the frames of the whole run (its last checkpoint is written there, complete).
        history: the rows of the checkpoint a resumed run continues from.
        frames: the frames of that checkpoint.
        logged: called with the frames of each checkpoint once the rows it covers are logged (the snapshots).
    """

    def __init__(
        self,
        save: Callable[[int, list[Row], bool], None],
        logger: Any,
        every_frames: int,
        planned: int,
        history: Sequence[Row] = (),
        frames: int = 0,
        logged: Callable[[int], object] | None = None,
    ) -> None:
        self.save, self.logger, self.logged = save, logger, logged
        self.every_frames, self.planned = every_frames, planned
        self.rows: list[Row] = list(history)
        self.new: list[dict[str, float]] = []
        self.pending: list[Row] = []
        self.saved = self.frames = frames

    def record(self, frames: int, metrics: dict[str, float]) -> None:
        """Adds one iteration's row; checkpoints and logs when the cadence (or the end of the run) is reached."""
        self.new.append(metrics)
        self.pending.append((frames, metrics))
        self.frames = frames
        if frames - self.saved >= self.every_frames or frames >= self.planned:
            self.rows += self.pending
            self.save(frames, self.rows, frames >= self.planned)
            for step, row in self.pending:  # only once the checkpoint covers them
                self.logger.log_scalars(row, step=step)
            self.pending, self.saved = [], frames
            if self.logged is not None:
                self.logged(frames)


def repair_logs(run_dir: Path, history: Sequence[tuple[int, Mapping[str, float]]], logger: Any) -> int:
    """Makes each logger hold every row of ``history`` (the checkpoint's rows) once; returns the rows re-logged.

    Each logger writes rows in step order, so a kill can only cut the end: CSV rows past the last whole
    row are dropped, and the rows after what each logger holds are logged again (wandb writes from a
    buffer, so a kill may lose its last rows; the re-logged ones go into the resumed segment).
    """
    csv_dir = run_dir / "csv" / "scalars"
    last = history[-1][0] if history else 0
    whole = [step for step in csv_steps(csv_dir) if step <= last]
    truncate_csv(csv_dir, after=max(whole, default=0))
    held = {"csv": max(whole, default=0), "wandb": max(wandb_steps(run_dir), default=0)}
    replayed = 0
    for step, metrics in history:
        for name in logger.loggers:
            if step > held[name]:
                logger.log_scalars(metrics, step=step, only=name)
                replayed += 1
    return replayed


def logs_missing(run_dir: Path, history: Sequence[tuple[int, Mapping[str, float]]], logger_cfg: Mapping) -> bool:
    """Whether an enabled logger lacks the last of ``history``'s rows (a kill after the final checkpoint)."""
    last = history[-1][0] if history else 0
    csv_short = logger_cfg["csv"] and max(csv_steps(run_dir / "csv" / "scalars"), default=0) < last
    return bool(csv_short or (logger_cfg["wandb"] and max(wandb_steps(run_dir), default=0) < last))

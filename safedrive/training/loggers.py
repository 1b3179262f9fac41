"""Run loggers: torchrl's CSVLogger and an offline WandbLogger, side by side in the run directory."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger
from torchrl.record.loggers.wandb import WandbLogger

from safedrive.training.logs import wandb_run_id


class RunLogger:
    """Sends every scalar to each enabled logger, at the same step (frames collected)."""

    def __init__(self, loggers: Mapping[str, Logger]) -> None:
        self.loggers = dict(loggers)

    def log_scalars(self, metrics: Mapping[str, float], step: int, only: str | None = None) -> None:
        """Logs one row at ``step`` (frames) to every logger, or to the ``only`` one."""
        for kind, logger in self.loggers.items():
            if only is not None and kind != only:
                continue
            if isinstance(logger, WandbLogger):  # wandb's own step is the frame count, across resumed segments
                logger.log_metrics(dict(metrics), step=step, override_global_step=True)
            else:
                for name, value in metrics.items():
                    logger.log_scalar(name, value, step=step)

    def close(self) -> None:
        """Ends the wandb run, so that the next job of a multirun opens its own."""
        wandb_logger = self.loggers.get("wandb")
        if wandb_logger is not None:
            wandb_logger.experiment.finish()


def make_logger(logger_cfg: Mapping[str, Any], run_dir: Path, run_name: str, config: dict[str, Any]) -> RunLogger:
    """CSV under ``<run_dir>/csv/scalars/``, wandb offline under ``<run_dir>/wandb/``, as the config enables.

    Both append: a resumed run adds its rows to the same CSV files, and a new offline wandb segment with
    the same run id (``wandb sync`` uploads the segments into one run).
    """
    loggers: dict[str, Logger] = {}
    if logger_cfg["csv"]:
        loggers["csv"] = CSVLogger(exp_name="csv", log_dir=str(run_dir))
    if logger_cfg["wandb"]:
        loggers["wandb"] = WandbLogger(
            exp_name=run_name,
            offline=True,
            save_dir=str(run_dir),
            project=logger_cfg["project"],
            config=config,
            reinit="finish_previous",
            id=wandb_run_id(run_dir),
            resume="allow",
            mode="offline",  # explicit: never depends on WANDB_MODE or a stored API key
            log_env_packages=False,
        )
    return RunLogger(loggers)

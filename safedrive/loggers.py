"""Run loggers: torchrl's CSVLogger and an offline WandbLogger, side by side in the run directory."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger
from torchrl.record.loggers.wandb import WandbLogger


class RunLogger:
    """Sends every scalar to each enabled logger, at the same step (frames collected)."""

    def __init__(self, loggers: Mapping[str, Logger]) -> None:
        self.loggers = dict(loggers)

    def log_scalars(self, metrics: Mapping[str, float], step: int) -> None:
        for logger in self.loggers.values():
            if isinstance(logger, WandbLogger):
                logger.log_metrics(dict(metrics), step=step)
            else:
                for name, value in metrics.items():
                    logger.log_scalar(name, value, step=step)

    def close(self) -> None:
        """Ends the wandb run, so that the next job of a multirun opens its own."""
        wandb_logger = self.loggers.get("wandb")
        if wandb_logger is not None:
            wandb_logger.experiment.finish()


def make_logger(logger_cfg: Mapping[str, Any], run_dir: Path, run_name: str, config: dict[str, Any]) -> RunLogger:
    """CSV under ``<run_dir>/csv/scalars/``, wandb offline under ``<run_dir>/wandb/``, as the config enables."""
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
            log_env_packages=False,
        )
    return RunLogger(loggers)

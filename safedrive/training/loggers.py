"""Run loggers: torchrl's CSVLogger and an offline WandbLogger, side by side in the run directory."""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from torchrl.record.loggers import Logger
from torchrl.record.loggers.csv import CSVLogger
from torchrl.record.loggers.wandb import WandbLogger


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


def wandb_run_id(run_dir: Path) -> str | None:
    """The id of the offline wandb run already in ``run_dir`` (a resumed run continues it), if any."""
    runs = sorted((run_dir / "wandb").glob("offline-run-*"))
    return runs[0].name.rsplit("-", 1)[-1] if runs else None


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


# The layout of a ``.wandb`` file (wandb's datastore, a LevelDB log): a file header, then fixed-size
# blocks of records, each record behind a header of crc32 (4 bytes), length (2) and kind (1).
WANDB_FILE_HEADER = 7  # bytes: ":W&B" magic, a version and a pad
WANDB_BLOCK = 32 * 1024  # bytes; a record never starts in the last 6 bytes of a block
RECORD_HEADER = struct.Struct("<IHB")  # crc32, length, kind
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4  # a whole record, or its first, middle or last fragment


def _records(data: bytes) -> Iterator[bytes]:
    """The records of a ``.wandb`` file, fragments joined; a record cut by a kill ends the file."""
    pos, partial = WANDB_FILE_HEADER, b""
    while pos + RECORD_HEADER.size <= len(data):
        if WANDB_BLOCK - pos % WANDB_BLOCK < RECORD_HEADER.size:  # a block's tail too short for a header: padding
            pos += WANDB_BLOCK - pos % WANDB_BLOCK
            continue
        _, length, kind = RECORD_HEADER.unpack_from(data, pos)
        start = pos + RECORD_HEADER.size
        if start + length > len(data):  # the file was cut inside this record (a kill)
            return
        chunk, pos = data[start : start + length], start + length
        if kind == FULL:
            yield chunk
        elif kind in (FIRST, MIDDLE):
            partial = chunk if kind == FIRST else partial + chunk
        elif kind == LAST:
            yield partial + chunk


def wandb_steps(run_dir: Path) -> list[int]:
    """The history steps in the offline wandb segments of ``run_dir``, in file order (what ``wandb sync`` sends).

    A kill can cut a segment short: wandb writes it from a buffer, so its last rows may be missing.
    """
    from google.protobuf.message import DecodeError
    from wandb.proto import wandb_internal_pb2

    steps = []
    for path in sorted((run_dir / "wandb").glob("offline-run-*/*.wandb")):
        for data in _records(path.read_bytes()):
            record = wandb_internal_pb2.Record()
            try:
                record.ParseFromString(data)
            except DecodeError:  # a damaged tail: what came before it stands
                break
            if record.WhichOneof("record_type") == "history":
                items = {"/".join(item.nested_key) or item.key: item.value_json for item in record.history.item}
                steps.append(int(items["_step"]))
    return steps

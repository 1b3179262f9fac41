"""What a run's logs hold on disk: the CSV rows written whole, and the steps of its offline wandb segments.

A kill can cut a CSV file's last row (``192,0.`` or ``19``); a row counts when it parses as ``step,value`` and ends
with a newline. This is the one rule that the log repair (:mod:`safedrive.training.recorder`) and the report share.
This module imports nothing heavy, so the report reads CSVs without TorchRL.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from pathlib import Path


def whole_rows(path: Path) -> list[tuple[int, str]]:
    """The ``step,value`` rows of a CSV file that were written whole (a kill can cut the last one)."""
    rows = []
    for line in path.read_text(errors="replace").splitlines(keepends=True):
        step, _, value = line.rstrip("\n").partition(",")
        try:
            float(value)
            rows.append((int(step), line))
        except ValueError:
            continue
        if not line.endswith("\n"):
            rows.pop()
    return rows


def truncate_csv(csv_dir: Path, after: int) -> None:
    """Keeps, in every CSV file under ``csv_dir``, the whole rows up to step ``after``."""
    for path in csv_dir.rglob("*.csv"):
        rows = [line for step, line in whole_rows(path) if step <= after]
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text("".join(rows))
        tmp.replace(path)


def csv_steps(csv_dir: Path) -> list[int]:
    """The steps of the ``frames`` CSV file: it is written last in each row, so its rows are whole ones."""
    path = csv_dir / "frames.csv"
    return [step for step, _ in whole_rows(path)] if path.is_file() else []


def wandb_run_id(run_dir: Path) -> str | None:
    """The id of the offline wandb run already in ``run_dir`` (a resumed run continues it), if any."""
    runs = sorted((run_dir / "wandb").glob("offline-run-*"))
    return runs[0].name.rsplit("-", 1)[-1] if runs else None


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

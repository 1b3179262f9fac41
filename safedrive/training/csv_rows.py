"""The rows of a logged CSV file that were written whole: the one rule the log repair and the report share.

A kill can cut a file's last row (``192,0.`` or ``19``); a row counts when it parses as ``step,value`` and
ends with a newline. This module imports nothing heavy, so the report reads CSVs without TorchRL.
"""

from __future__ import annotations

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

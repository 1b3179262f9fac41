"""Learning curves over seeds, with reference policies as horizontal lines: the section that ``safedrive.report``
(per variant) and ``safedrive.frontier`` (per config) write.

Each seed's CSV series is smoothed by a trailing mean over ``smooth`` batches; the line is the mean over seeds
and the band its 95% Student-t interval. A reference is an ``eval.json`` of ``safedrive.evaluate --rule`` (the
rule, constant SLOWER behind the shield): its evaluated mean is drawn across the whole axis.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from safedrive.analysis import plots

FIGURE = "learning.png"


class HasScalars(Protocol):
    scalars: dict[str, dict[int, float]]
    variant: str


def trailing_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values present (NaN: absent), at each index.

    >>> trailing_mean(np.array([1.0, np.nan, 3.0, 5.0]), 2).tolist()
    [1.0, nan, 3.0, 4.0]
    """
    out = np.full_like(values, np.nan)
    for i in range(len(values)):
        chunk = values[max(0, i - window + 1) : i + 1]
        if not np.isnan(values[i]) and np.any(~np.isnan(chunk)):
            out[i] = np.nanmean(chunk)
    return out


def curve_matrix(runs: Sequence[HasScalars], metric: str, window: int) -> tuple[np.ndarray, np.ndarray]:
    """(frames, [frames x seeds]) with NaN where a seed logged nothing (no episode ended in that batch)."""
    frames = np.array(sorted({step for run in runs for step in run.scalars.get(metric, {})}))
    columns = []
    for run in runs:
        series = np.array([run.scalars.get(metric, {}).get(int(step), np.nan) for step in frames])
        columns.append(trailing_mean(series, window))
    return frames, np.stack(columns, axis=1)


def read_references(paths: Sequence[Path]) -> list[dict[str, Any]]:
    """The reference evaluations (``eval.json`` files) at ``paths``."""
    return [json.loads(Path(path).read_text()) for path in paths]


def has_curves(run: HasScalars) -> bool:
    """Whether ``run`` logged both learning curves (a refitted or copied policy has no training logs)."""
    return set(plots.LEARNING_METRICS) <= set(run.scalars)


def learning_section(
    groups: Mapping[str, Sequence[HasScalars]], out_dir: Path, smooth: int, references: Sequence[Mapping[str, Any]]
) -> list[str]:
    """Writes ``learning.png`` for ``groups`` (name -> its seeds' runs) and returns its markdown section; nothing
    when no run logged the curves (runs older than ``train/collisions_per_100km``)."""
    logged = {name: g for name, g in groups.items() if all(has_curves(r) for r in g)}
    if not logged:
        return []
    curves = {name: {m: curve_matrix(g, m, smooth) for m in plots.LEARNING_METRICS} for name, g in logged.items()}
    plots.learning_figure(out_dir / FIGURE, curves, references)
    lines = ["## Learning curves", "", f"![learning curves]({FIGURE})", ""]
    lines.append(f"Trailing mean over {smooth} batches per seed, the mean over seeds and a 95% t band.")
    for reference in references:
        m = reference["metrics"]
        lines.append(
            f"- reference {reference['variant']} ({reference['episodes']} episodes, eval seed "
            f"{reference['eval_seed']}): env return {m['env_return']['mean']:.1f}, "
            f"{m['collisions_per_100km']['mean']:.1f} collisions per 100 km"
        )
    return [*lines, ""]

"""Confidence intervals and tests used by evaluation, fidelity and the report (95% unless told)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from scipy import stats

Interval = tuple[float, float, float]  # (estimate, low, high)


def mean_ci(values: torch.Tensor | np.ndarray | Sequence[float], level: float = 0.95) -> Interval:
    """Mean and a Student-t interval; NaN bounds for fewer than 2 values (no interval), zero width for no spread."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    n = x.size
    mean = float(x.mean()) if n else math.nan
    if n < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * float(x.std(ddof=1)) / math.sqrt(n)
    return mean, mean - half, mean + half


def wilson_ci(successes: int, n: int, level: float = 0.95) -> Interval:
    """A proportion and its Wilson score interval, which stays inside [0, 1] and is not empty at 0 or n."""
    p = successes / n
    z = float(stats.norm.ppf(0.5 + level / 2))
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


def ratio_ci(numerators: np.ndarray, denominators: np.ndarray, level: float = 0.95) -> Interval:
    """``sum(num) / sum(den)`` with a delta-method t interval over the paired units, floored at 0.

    Used for collisions per distance: episodes are the units, so long episodes weigh more. With no
    event at all the interval is [0, -ln(0.025) / sum(den)] (the exact Poisson bound, 3.69 events); with
    events in a single unit the bounds are NaN (no interval).
    """
    num = np.asarray(numerators, dtype=np.float64)
    den = np.asarray(denominators, dtype=np.float64)
    n = num.size
    ratio = float(num.sum() / den.sum())
    if num.sum() == 0:  # no event: the exact Poisson upper bound, -ln(alpha / 2) events over the exposure
        return 0.0, 0.0, float(-math.log((1 - level) / 2) / den.sum())
    if n < 2:  # one unit with events: no spread to estimate, no interval
        return ratio, math.nan, math.nan
    residual = num - ratio * den
    se = float(residual.std(ddof=1)) / (math.sqrt(n) * float(den.mean()))
    half = float(stats.t.ppf(0.5 + level / 2, n - 1)) * se
    return ratio, max(0.0, ratio - half), ratio + half


def welch_p(a: Sequence[float], b: Sequence[float]) -> float:
    """Two-sided p-value of Welch's t-test (unequal variances).

    NaN with fewer than 2 values on a side (no test); with no spread on either side, 1.0 for equal means
    and 0.0 for different ones (the values are exact).
    """
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.size < 2 or y.size < 2:
        return math.nan
    if x.std() == 0 and y.std() == 0:
        return 1.0 if x.mean() == y.mean() else 0.0
    return float(stats.ttest_ind(x, y, equal_var=False).pvalue)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the input order (NaN, no test, stays NaN and is not counted)."""
    tested = [i for i, p in enumerate(p_values) if not math.isnan(p)]
    adjusted = [math.nan] * len(p_values)
    for index, value in zip(tested, _holm([p_values[i] for i in tested]), strict=True):
        adjusted[index] = value
    return adjusted


def _holm(p_values: Sequence[float]) -> list[float]:
    order = sorted(range(len(p_values)), key=lambda i: p_values[i])
    adjusted = [0.0] * len(p_values)
    running = 0.0
    for rank, index in enumerate(order):
        running = max(running, min(1.0, (len(p_values) - rank) * p_values[index]))
        adjusted[index] = running
    return adjusted

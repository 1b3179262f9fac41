"""The report's figures: curves over seeds with 95% bands, one colour per variant in every figure."""

from __future__ import annotations

import io
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import matplotlib.figure
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from PIL import Image
from scipy import stats

from safedrive.analysis.stats import mean_ci
from safedrive.config import variants

DPI = 100
PALETTE = 64  # colours in a saved figure
CURVE_SIZE = (11.0, 4.0)  # inches: 1100 x 400 pixels
SINGLE_SIZE = (7.0, 4.5)  # 700 x 450 pixels
# The training metric of each panel of :func:`learning_figure` -> the evaluation metric of its reference lines.
LEARNING_METRICS = {"train/env_return": "env_return", "train/collisions_per_100km": "collisions_per_100km"}
REFERENCE_COLOURS = ["black", "#7f7f7f", "#bcbd22"]
STYLES = ("-", ":", "--")
EXTRA = ["#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]


def save(fig: matplotlib.figure.Figure, path: Path, dpi: float = DPI) -> None:
    """Writes ``fig`` to ``path`` as a PNG of 64 palette colours: a line plot loses nothing visible, and the file is
    a third of matplotlib's own, so that committed figures stay small."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(colors=PALETTE, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)


def colour(variant: str, order: Sequence[str]) -> str:
    known = variants.registry()
    if variant in known:
        return known[variant].colour
    others = [name for name in order if name not in known]
    return EXTRA[others.index(variant) % len(EXTRA)]


def title(variant: str) -> str:
    return variants.title(variant)


def band(matrix: np.ndarray, level: float = 0.95) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over seeds (columns) and a Student-t band, per row; rows with one seed get a zero-width band."""
    n = np.sum(~np.isnan(matrix), axis=1)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # rows with a single seed
        mean = np.nanmean(matrix, axis=1)
        sd = np.nanstd(matrix, axis=1, ddof=1) if matrix.shape[1] > 1 else np.zeros(len(matrix))
        t = stats.t.ppf(0.5 + level / 2, np.maximum(n - 1, 1))
        half = np.where(n > 1, t * sd / np.sqrt(np.maximum(n, 1)), 0.0)
    return mean, mean - half, mean + half


def _curve(ax, frames: np.ndarray, matrix: np.ndarray, colour_: str, label: str, style: str = "-") -> None:
    mean, low, high = band(matrix)
    ax.plot(frames, mean, style, color=colour_, label=label, linewidth=1.8)
    ax.fill_between(frames, low, high, color=colour_, alpha=0.2, linewidth=0)


def training_figure(
    path: Path, variant: str, order: Sequence[str], curves: Mapping[str, tuple[np.ndarray, np.ndarray]], seeds: int
) -> None:
    """Figures 1-3: episode return (training and env) and episode length against frames, for one variant."""
    c = colour(variant, order)
    fig, (left, right) = plt.subplots(1, 2, figsize=CURVE_SIZE, dpi=DPI)
    frames, shaped = curves["train/episode_return"]
    _curve(left, frames, shaped, c, "training reward (the variant's shaped return)")
    frames, env = curves["train/env_return"]
    _curve(left, frames, env, "#444444", "env reward (unshaped return)", "--")
    left.set(title="Average episode return", xlabel="training frames", ylabel="return per episode")
    left.legend(loc="lower right", fontsize=8)
    frames, length = curves["train/episode_length"]
    _curve(right, frames, length, c, "episode length")
    right.set(title="Average episode length", xlabel="training frames", ylabel="episode length (policy steps)")
    fig.suptitle(f"{title(variant)}: mean over {seeds} seeds, 95% t band")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def length_boxplot(path: Path, samples: Mapping[str, np.ndarray], order: Sequence[str], cutoff: str) -> None:
    """Figure 4: the distribution of per-batch mean episode lengths once training has stabilised."""
    fig, ax = plt.subplots(figsize=SINGLE_SIZE, dpi=DPI)
    names = [name for name in order if name in samples]
    boxes = ax.boxplot([samples[name] for name in names], patch_artist=True, widths=0.5)
    for patch, name in zip(boxes["boxes"], names, strict=True):
        patch.set(facecolor=colour(name, order), alpha=0.5)
    ax.set_xticks(range(1, len(names) + 1), [title(name) for name in names])
    ax.set(
        title=f"Average episode length {cutoff} (batches pooled over seeds)",
        ylabel="mean episode length per batch (policy steps)",
        xlabel="variant",
    )
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def metric_figure(
    path: Path, curves: Mapping[str, tuple[np.ndarray, np.ndarray]], order: Sequence[str], heading: str, ylabel: str
) -> None:
    """All variants' curves of one metric against frames, in one axes."""
    fig, ax = plt.subplots(figsize=SINGLE_SIZE, dpi=DPI)
    for name in order:
        if name in curves:
            frames, matrix = curves[name]
            _curve(ax, frames, matrix, colour(name, order), f"{title(name)} ({matrix.shape[1]} seeds)")
    ax.set(title=heading, xlabel="training frames", ylabel=ylabel)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def series_matrix(series: Sequence[Mapping[int, float]]) -> tuple[np.ndarray, np.ndarray]:
    """The steps of all ``series`` and a (steps x series) matrix, NaN where a series has no row."""
    steps = np.array(sorted({step for s in series for step in s}))
    matrix = np.array([[s.get(int(step), np.nan) for s in series] for step in steps], dtype=float)
    return steps, matrix


def frontier_figure(
    path: Path,
    points: Mapping[str, Sequence[Sequence[float]]],
    variants_of: Mapping[str, str],
    references: Sequence[Mapping] = (),
) -> None:
    """Env return against collisions per 100 km: each run, and each config's mean with 95% t intervals; each
    reference policy with its interval over episodes."""
    fig, ax = plt.subplots(figsize=SINGLE_SIZE, dpi=DPI)
    order = list(dict.fromkeys(variants_of.values()))
    markers = "osD^vP*X"
    for i, (name, runs) in enumerate(points.items()):
        xy = np.asarray(runs, dtype=float)
        c = colour(variants_of[name], order)
        marker = markers[i % len(markers)]
        ax.scatter(xy[:, 0], xy[:, 1], color=c, alpha=0.35, s=18, marker=marker, linewidths=0)
        (mx, lx, hx), (my, ly, hy) = (mean_ci(xy[:, k]) for k in (0, 1))
        ax.errorbar(
            mx,
            my,
            xerr=[[mx - lx], [hx - mx]],
            yerr=[[my - ly], [hy - my]],
            color=c,
            marker=marker,
            markersize=7,
            capsize=3,
            label=f"{name} ({len(xy)} seeds)",
        )
    for j, reference in enumerate(references):
        m = reference["metrics"]
        x, y = m["collisions_per_100km"], m["env_return"]
        ax.errorbar(
            x["mean"],
            y["mean"],
            xerr=[[x["mean"] - x["low"]], [x["high"] - x["mean"]]],
            yerr=[[y["mean"] - y["low"]], [y["high"] - y["mean"]]],
            color=REFERENCE_COLOURS[j % len(REFERENCE_COLOURS)],
            marker="*",
            markersize=11,
            capsize=3,
            label=f"{reference['variant']} reference ({reference['episodes']} episodes)",
        )
    _finish(fig, ax, path, "collisions per 100 km (lower is safer)", "env return per episode")


def learning_figure(
    path: Path,
    curves: Mapping[str, Mapping[str, tuple[np.ndarray, np.ndarray]]],
    references: Sequence[Mapping] = (),
) -> None:
    """Env return and collisions per 100 km against frames, per config (the mean over seeds, a 95% band; one
    colour per config), with each reference policy's evaluated mean as a horizontal line. The collisions axis
    is linear up to 10 per 100 km and logarithmic above, so that the first batches' hundreds leave room for the
    rest."""
    fig, axes = plt.subplots(1, 2, figsize=CURVE_SIZE, dpi=DPI)
    palette = plt.get_cmap("tab10").colors
    for i, (name, metrics) in enumerate(curves.items()):
        for ax, metric in zip(axes, LEARNING_METRICS, strict=True):
            frames, matrix = metrics[metric]
            _curve(ax, frames, matrix, palette[i % len(palette)], f"{name} ({matrix.shape[1]} seeds)")
    for j, reference in enumerate(references):
        for ax, metric in zip(axes, LEARNING_METRICS.values(), strict=True):
            value = reference["metrics"][metric]["mean"]
            label = f"{reference['variant']} ({reference['episodes']} episodes): {value:.3g}"
            ax.axhline(value, color=REFERENCE_COLOURS[j % len(REFERENCE_COLOURS)], linestyle="--", label=label)
    axes[1].set_yscale("symlog", linthresh=10)
    axes[1].set_ylim(bottom=0)  # a t band over few seeds can reach below 0; no rate does
    for ax, ylabel in zip(axes, ("env return per episode", "collisions per 100 km"), strict=True):
        ax.set_xlabel("frames")
        ax.set_ylabel(ylabel)
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("training episodes (the training env); dashed: the references, evaluated", fontsize=9)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def lambda_figure(
    path: Path, curves: Mapping[str, tuple[np.ndarray, np.ndarray]], variants_of: Mapping[str, str]
) -> None:
    """Lambda against frames: the mean over seeds with a 95% band, per lagrangian config."""
    fig, ax = plt.subplots(figsize=SINGLE_SIZE, dpi=DPI)
    order = list(dict.fromkeys(variants_of.values()))
    for i, (name, (frames, matrix)) in enumerate(curves.items()):
        _curve(ax, frames, matrix, colour(variants_of[name], order), f"{name} ({matrix.shape[1]} seeds)", STYLES[i % 3])
    _finish(fig, ax, path, "frames", "lambda")


def _finish(fig: plt.Figure, ax: plt.Axes, path: Path, xlabel: str, ylabel: str) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)

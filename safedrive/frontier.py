"""The safety-return frontier of evaluated runs: env return against collisions per 100 km, per config.

    python -m safedrive.frontier outputs/multirun/safety/main outputs/multirun/safety/constraints \\
        --reference outputs/reference/rule/eval.json --out docs/safety

A run is a directory with a ``config.yaml`` and the evaluation file; its CSV training logs are read where it has
them (a refitted or copied policy has none: it is drawn and tabled, and left out of the learning curves).
Runs are grouped by config: the variant, and the variant, PPO and env keys in which runs of that variant
differ (``lagrangian cost_limit=0.3``), or by ``--label DIR=NAME`` for the runs under one of the paths; each seed
is one sample. It writes:

- ``frontier.png``: one small point per run, and each config's mean over seeds with 95% t intervals on both
  axes; the reference policy (``--reference``, an ``eval.json`` of ``safedrive.evaluate --rule``) with its
  interval over episodes (``--reference`` is repeatable);
- ``learning.png``: env return and collisions per 100 km against frames per config (the mean over seeds, a
  95% band), the references as horizontal lines;
- ``lambda.png``: lambda against frames for the lagrangian configs (mean over seeds, 95% band);
- ``frontier.md``: the table (mean [95% CI] over seeds; the frames trained and the training wall time, from each
  run's last ``perf/fps``), the tests against the baseline (Welch, Holm over the
  configs), the crash attribution, the action shares, and for each reference evaluated on the runs' episodes
  the crashing episodes each run shares with it (``safedrive.analysis.shared``, McNemar's exact test).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from safedrive.analysis import plots
from safedrive.analysis.behaviour import behaviour
from safedrive.analysis.learning import has_curves, learning_section, read_references
from safedrive.analysis.runs import Run, load_runs
from safedrive.analysis.shared import paired_section, shared_section
from safedrive.analysis.stats import holm, mean_ci, welch_p
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.common.metric_names import ROAD_METRICS
from safedrive.config.cli import composed
from safedrive.config.resume import not_results
from safedrive.config.saved import flat, load_saved

AXES = ("collisions_per_100km", "env_return")
COLUMNS = {
    "env_return": "env return",
    "collision_rate": "collision rate",
    "collisions_per_100km": "collisions / 100 km",
    "mean_speed": "mean speed (m/s)",
    "episode_length": "episode length",
}
# On a road whose episode ends at the destination (the evaluations hold ROAD_METRICS): the arrivals beside them.
ARRIVAL_COLUMNS = {
    "env_return": "env return",
    "collision_rate": "collision rate",
    "arrival_rate": "arrival rate",
    "time_to_arrive": "time to arrive (s)",
    "collisions_per_100_episodes": "collisions / 100 crossings",
    "mean_speed": "mean speed (m/s)",
    "episode_length": "episode length",
}


def columns_of(groups: Mapping[str, list[Run]], eval_file: str) -> dict[str, str]:
    """:data:`ARRIVAL_COLUMNS` where every run's evaluation has the arrival metrics, else :data:`COLUMNS`."""
    runs = [run for group in groups.values() for run in group]
    arriving = all(set(ROAD_METRICS) <= set(run.evaluations[eval_file]["metrics"]) for run in runs)
    return ARRIVAL_COLUMNS if arriving else COLUMNS


def labels(runs: Sequence[Run]) -> dict[Path, str]:
    """Each run's config label: its variant, plus the keys that tell it apart: outside the variant node, those
    that differ between any runs (``obs_norm=True``); inside it, those that differ between runs of that variant
    (``cost_limit=0.3``). A key that a run's config lacks (an older run) reads as today's default."""
    # a key that an older run's config lacks (added since) reads as today's default, not as a difference
    same_for_all = {"seed", *not_results()}  # not results
    defaults = {k: v for k, v in flat(OmegaConf.to_container(composed(), resolve=True)).items() if k[:8] != "variant."}
    configs = {run.path: defaults | flat(OmegaConf.to_container(load_saved(run.path))) for run in runs}

    def differ(key: str, among: Sequence[Run]) -> bool:
        return len({str(configs[other.path].get(key)) for other in among}) > 1

    out = {}
    for run in runs:
        same = [other for other in runs if other.variant == run.variant]
        keys = sorted(
            key
            for key in configs[run.path]
            if key not in same_for_all and differ(key, same if key.startswith("variant.") else runs)
        )
        parts = [f"{key.rsplit('.', 1)[-1]}={configs[run.path][key]}" for key in keys]
        out[run.path] = " ".join([run.variant, *parts])
    return out


def group_runs(runs: Sequence[Run], eval_file: str, named: Mapping[Path, str] | None = None) -> dict[str, list[Run]]:
    """Runs by config label; ``named`` (a directory -> a label) names the runs under a directory by hand."""
    missing = [str(run.path) for run in runs if eval_file not in run.evaluations]
    if missing:
        raise ConfigError(f"{len(missing)} runs lack {eval_file}, e.g. {missing[0]}; run safedrive.evaluate first")
    names = labels(runs)
    for run in runs:
        for directory, label in (named or {}).items():
            # as given (a directory of links to runs elsewhere) or as resolved
            if run.path.absolute().is_relative_to(directory.absolute()) or run.path.resolve().is_relative_to(
                directory.resolve()
            ):
                names[run.path] = label
    order = {name: i for i, name in enumerate(plots.variants.registry())}
    groups: dict[str, list[Run]] = {}
    for run in sorted(runs, key=lambda r: (order.get(r.variant, 99), names[r.path], r.seed)):
        groups.setdefault(names[run.path], []).append(run)
    return groups


def per_seed(groups: Mapping[str, list[Run]], eval_file: str, metric: str) -> dict[str, list[float]]:
    return {name: [metric_of(run, eval_file, metric) for run in group] for name, group in groups.items()}


def metric_of(run: Run, eval_file: str, metric: str) -> float:
    return run.evaluations[eval_file]["metrics"][metric]["mean"]


def tests_against(
    groups: Mapping[str, list[Run]], eval_file: str, baseline: str, columns: Mapping[str, str] = COLUMNS
) -> list[dict[str, Any]]:
    """Welch's t-test of each config against ``baseline``, per metric, Holm-corrected over the configs."""
    rows = []
    for metric in columns:
        values = per_seed(groups, eval_file, metric)
        others = [name for name in groups if name != baseline]
        raw = [welch_p(values[name], values[baseline]) for name in others]
        for name, p, adjusted in zip(others, raw, holm(raw), strict=True):
            ratio = float(np.mean(values[name]) / np.mean(values[baseline])) if np.mean(values[baseline]) else np.nan
            rows.append({"metric": metric, "config": name, "ratio": ratio, "p": p, "p_holm": adjusted})
    return rows


def _cell(values: Sequence[float]) -> str:
    mean, low, high = mean_ci(values)
    return f"{mean:.3g} [{low:.3g}, {high:.3g}]"


def training_minutes(run: Run) -> float:
    """A run's training wall time: its frames over its last ``perf/fps`` (the rate since its last start)."""
    fps = run.scalars.get("perf/fps", {})
    if not fps:
        return float("nan")
    last = max(fps)
    return last / fps[last] / 60


def table(
    groups: Mapping[str, list[Run]],
    eval_file: str,
    references: Sequence[Mapping[str, Any]],
    columns: Mapping[str, str] = COLUMNS,
) -> list[str]:
    head = ["config", "seeds", *columns.values(), "frames", "training (min)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, group in groups.items():
        cells = [_cell(per_seed({name: group}, eval_file, metric)[name]) for metric in columns]
        frames = {run.evaluations[eval_file].get("frames") for run in group}
        minutes = [training_minutes(r) for r in group]
        cells += [
            " / ".join(str(f) for f in sorted(frames, key=str)),
            "-" if np.isnan(minutes).all() else f"{np.nanmean(minutes):.1f}",
        ]
        lines.append(f"| {name} | {len(group)} | " + " | ".join(cells) + " |")
    for reference in references:
        m = reference["metrics"]
        cells = [f"{m[k]['mean']:.3g} [{m[k]['low']:.3g}, {m[k]['high']:.3g}]" for k in columns]
        name = f"{reference['variant']} (reference, {reference['episodes']} episodes)"
        lines.append(f"| {name} | - | " + " | ".join(cells) + " | - | - |")
    return lines


def unlogged_lines(groups: Mapping[str, list[Run]]) -> list[str]:
    """A sentence naming the configs with a run that has no training curves (a refitted or copied policy)."""
    names = [name for name, group in groups.items() if not all(has_curves(r) for r in group)]
    if not names:
        return []
    listed = ", ".join(f"`{name}`" for name in names)
    return [
        f"No training logs for some runs of {listed} (a refitted or copied policy: the evaluation alone); "
        "those configs are left out of the learning curves, and their training time is that of the runs "
        "with logs, or `-`.",
        "",
    ]


def default_baseline(groups: Mapping[str, Any]) -> str | None:
    """The first config whose variant is the baseline."""
    return next((name for name in groups if name.split()[0] == "baseline"), None)


def test_lines(
    groups: Mapping[str, list[Run]], eval_file: str, baseline: str | None, columns: Mapping[str, str] = COLUMNS
) -> list[str]:
    baseline = baseline or default_baseline(groups)
    if baseline is None or len(groups) < 2:
        return []
    if baseline not in groups:
        raise ConfigError(f"--baseline {baseline!r} is not one of the configs: {', '.join(groups)}")
    lines = [f"Against `{baseline}` (ratio of means; Welch's t-test, Holm over the configs):", ""]
    lines += ["| metric | config | ratio to baseline | p | p (Holm) |", "|---|---|---|---|---|"]
    for row in tests_against(groups, eval_file, baseline, columns):
        numbers = f"{row['ratio']:.3g} | {row['p']:.3g} | {row['p_holm']:.3g}"
        lines.append(f"| {columns[row['metric']]} | {row['config']} | {numbers} |")
    return [*lines, ""]


def build(
    paths: Sequence[Path],
    out_dir: Path,
    eval_file: str,
    reference_paths: Sequence[Path] = (),
    baseline: str | None = None,
    smooth: int = 5,
    named: Mapping[Path, str] | None = None,
) -> str:
    """Writes the figures and ``frontier.md`` to ``out_dir``; returns the markdown."""
    runs = [run for path in paths for run in load_runs(path, [eval_file], logs=False)]
    groups = group_runs(runs, eval_file, named)
    references = read_references(reference_paths)
    columns = columns_of(groups, eval_file)
    out_dir.mkdir(parents=True, exist_ok=True)
    points = {name: [[metric_of(r, eval_file, m) for m in AXES] for r in group] for name, group in groups.items()}
    variants_of = {name: group[0].variant for name, group in groups.items()}
    plots.frontier_figure(out_dir / "frontier.png", points, variants_of, references)
    first = next(iter(groups.values()))[0].evaluations[eval_file]
    lines = [
        "# Safety-return frontier",
        "",
        f"{first['episodes']} episodes per run, {first['policy']} policy, {first['backend']} backend, eval seed "
        f"{first['eval_seed']}; each cell is the mean over seeds with a 95% t interval.",
        "",
        "![frontier](frontier.png)",
        "",
        *table(groups, eval_file, references, columns),
        "",
        *unlogged_lines(groups),
        *test_lines(groups, eval_file, baseline, columns),
        *paired_section(groups, eval_file, baseline or default_baseline(groups)),
        "Crash attribution (from each crash's last observation) and action shares:",
        "",
        *behaviour(groups, eval_file),
        "",
        *shared_section(groups, eval_file, references),
    ]
    lagrangian = {name: g for name, g in groups.items() if any("lagrangian/lambda" in r.scalars for r in g)}
    if lagrangian:
        curves = {
            name: plots.series_matrix([r.scalars["lagrangian/lambda"] for r in g]) for name, g in lagrangian.items()
        }
        plots.lambda_figure(out_dir / "lambda.png", curves, {name: variants_of[name] for name in curves})
        lines += ["", "![lambda](lambda.png)"]
    lines += ["", *learning_section(groups, out_dir, smooth, references)]
    text = "\n".join(lines) + "\n"
    (out_dir / "frontier.md").write_text(text)
    return text


def main(argv: Sequence[str] | None = None) -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", type=Path, nargs="+", help="multirun directories (or run directories)")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--eval-file", default="eval.json", help="the evaluation file of each run (eval.json)")
    parser.add_argument(
        "--reference",
        type=Path,
        action="append",
        default=[],
        help="an eval.json of a reference policy (evaluate --rule), repeatable",
    )
    parser.add_argument("--smooth", type=int, default=5, help="the learning curves' trailing mean, in batches (5)")
    parser.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="DIR=NAME",
        help="name the runs under DIR (one of the paths) NAME, instead of by their differing keys; repeatable",
    )
    parser.add_argument("--baseline", help="the config the others are tested against (default: the first baseline)")
    args = parser.parse_args(argv)
    for reference in args.reference:
        if not reference.is_file():
            parser.error(f"--reference {reference} is not a file")
    if args.smooth < 1:
        parser.error(f"--smooth={args.smooth} is not allowed; --smooth must be >= 1")
    named = {}
    for label in args.label:
        directory, sep, name = label.partition("=")
        if not sep or not name or Path(directory) not in args.paths:
            parser.error(f"--label {label!r} is not allowed; --label must be DIR=NAME with DIR one of the paths")
        named[Path(directory)] = name
    try:
        print(build(args.paths, args.out, args.eval_file, args.reference, args.baseline, args.smooth, named))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()

"""Report a sweep: the paper's Figures 1-4 over seeds, collisions against frames, and the final table.

    python -m safedrive.evaluate outputs/multirun/<time>      # first: eval.json in every run
    python -m safedrive.report outputs/multirun/<time>        # then: PNGs and report.md in <time>/report/

Runs are grouped by variant (``variant.name`` in each run's ``config.yaml``); each seed is one sample.

- Curves (Figures 1-3, collisions, and the learning curves of env return and collisions per 100 km, where
  each ``--reference``, an eval.json of a reference policy, adds a horizontal line): each seed's CSV series is
  smoothed by a trailing mean over ``--smooth`` batches; the line is the mean over seeds and the band its 95%
  Student-t interval.
- Figure 4: the per-batch mean episode length of every batch after training "stabilised", pooled over
  seeds. Default cut-off: the second half of each run's frames (``--stable-fraction 0.5``). The paper's
  "(episode>70)" is ``--stable-after-episodes 70``; with 64 envs the first batch alone holds about 150
  episodes, so that reading keeps almost every batch, the untrained first ones included.
- The final tables, one per evaluation file (``eval.json``, ``eval_stochastic.json``): each run gives
  one value per seed; the cell is the mean over seeds with a 95% t interval. Two variants differ
  significantly on a metric when Welch's two-sided t-test on the per-seed values, Holm-Bonferroni
  corrected over the pairs of variants, gives p < 0.05.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from safedrive.analysis import plots
from safedrive.analysis.behaviour import behaviour
from safedrive.analysis.learning import curve_matrix, learning_section, read_references
from safedrive.analysis.runs import CURVES, Run, load_runs
from safedrive.analysis.stats import holm, mean_ci, welch_p
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.common.metric_names import EVAL_METRICS as METRICS
from safedrive.config import variants
from safedrive.config.resume import not_results
from safedrive.config.saved import flat, load_saved

EVAL_FILES = ("eval.json", "eval_stochastic.json", "eval_gym.json", "eval_gym_stochastic.json")
EVAL_SETUP = ("episodes", "policy", "backend", "eval_seed")


@dataclass
class Cutoff:
    """Where Figure 4 starts: past ``fraction`` of a run's frames, or past its first ``episodes`` episodes."""

    fraction: float = 0.5
    episodes: int | None = None

    @property
    def label(self) -> str:
        if self.episodes is not None:
            return f"after episode {self.episodes}"
        return f"after {self.fraction:.0%} of the frames"


def pooling_warnings(groups: dict[str, list[Run]]) -> list[str]:
    """One sentence per variant whose runs are not seeds of one config: a key that differs, a repeated seed."""
    found = []
    for name, runs in groups.items():
        configs = [flat(OmegaConf.to_container(load_saved(run.path))) for run in runs]
        first = configs[0]
        for run, config in zip(runs[1:], configs[1:], strict=True):
            keys = sorted((first.keys() | config.keys()) - {"seed", *not_results()})  # seeds of one config
            key = next((k for k in keys if (k in first, first.get(k)) != (k in config, config.get(k))), None)
            if key is not None:
                there, here = (repr(c[key]) if key in c else "absent" for c in (first, config))
                found.append(
                    f"variant {name} pools runs whose configs differ in {key} ({there} in {runs[0].path}, "
                    f"{here} in {run.path}); its intervals mix configs"
                )
                break
        seeds = [run.seed for run in runs]
        repeated = next((seed for seed in seeds if seeds.count(seed) > 1), None)
        if repeated is not None:
            paths = ", ".join(str(run.path) for run in runs if run.seed == repeated)
            found.append(
                f"variant {name} pools {seeds.count(repeated)} runs of seed {repeated} ({paths}); "
                "its intervals count that seed more than once"
            )
    return found


def variant_order(runs: Sequence[Run]) -> list[str]:
    names = {run.variant for run in runs}
    order = list(variants.registry())
    return [name for name in order if name in names] + sorted(names - set(order))


def stable_lengths(runs: Sequence[Run], cutoff: Cutoff) -> np.ndarray:
    """Per-batch mean episode lengths of the batches past the cut-off, pooled over runs."""
    samples = []
    for run in runs:
        steps = sorted(run.scalars["train/episodes"])
        seen = np.cumsum([run.scalars["train/episodes"][step] for step in steps])
        lengths = run.scalars["train/episode_length"]
        for step, episodes in zip(steps, seen, strict=True):
            past = episodes > cutoff.episodes if cutoff.episodes is not None else step > cutoff.fraction * steps[-1]
            if past and step in lengths:
                samples.append(lengths[step])
    return np.array(samples)


def final_table(
    groups: dict[str, list[Run]], eval_file: str
) -> tuple[dict[str, dict[str, tuple[float, float, float, int]]], list[dict]]:
    """Per variant and metric: (mean over seeds, low, high, seeds); and the pairwise tests."""
    values = {
        name: {metric: [run.evaluations[eval_file]["metrics"][metric]["mean"] for run in runs] for metric in METRICS}
        for name, runs in groups.items()
    }
    cells = {name: {m: (*mean_ci(v), len(v)) for m, v in metrics.items()} for name, metrics in values.items()}
    tests = []
    for metric in METRICS:
        pairs = list(itertools.combinations(groups, 2))
        raw = [welch_p(values[a][metric], values[b][metric]) for a, b in pairs]
        for (a, b), p, adjusted in zip(pairs, raw, holm(raw), strict=True):
            diff = float(np.mean(values[a][metric]) - np.mean(values[b][metric]))
            tests.append({"metric": metric, "a": a, "b": b, "diff": diff, "p": p, "p_holm": adjusted})
    return cells, tests


def cell(mean: float, low: float, high: float, seeds: int) -> str:
    """``mean [low, high]``; with one seed there is no interval over seeds."""
    return f"{mean:.3g} [{low:.3g}, {high:.3g}]" if seeds > 1 else f"{mean:.3g} (1 seed: no interval)"


def markdown_table(cells: dict[str, dict[str, tuple[float, float, float, int]]]) -> str:
    names = list(cells)
    head = "| metric | " + " | ".join(f"{plots.title(n)} ({cells[n]['env_return'][3]} seeds)" for n in names) + " |"
    lines = [head, "|" + "---|" * (len(names) + 1)]
    for metric, label in METRICS.items():
        row = [cell(*cells[n][metric][:3], seeds=cells[n][metric][3]) for n in names]
        lines.append(f"| {label} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def markdown_tests(tests: Sequence[dict]) -> str:
    lines = [
        "| metric | pair | difference (a - b) | p (Welch) | p (Holm) | significant at 0.05 |",
        "|---|---|---|---|---|---|",
    ]
    for t in tests:
        pair = f"{plots.title(t['a'])} - {plots.title(t['b'])}"
        sig = "n/a" if math.isnan(t["p_holm"]) else "yes" if t["p_holm"] < 0.05 else "no"
        p, p_holm = ("n/a" if math.isnan(v) else f"{v:.3g}" for v in (t["p"], t["p_holm"]))
        lines.append(f"| {METRICS[t['metric']]} | {pair} | {t['diff']:.3g} | {p} | {p_holm} | {sig} |")
    return "\n".join(lines)


def training_table(groups: dict[str, list[Run]], last: int) -> list[str]:
    """Each seed's mean over its last ``last`` batches, then the mean over seeds with a 95% t interval."""
    names = list(groups)
    lines = [
        f"## End of training: the last {last} batches",
        "",
        f"Each seed's mean over its last {last} batches; mean over seeds with a 95% t interval.",
        "",
        "| metric | " + " | ".join(plots.title(n) for n in names) + " |",
        "|" + "---|" * (len(names) + 1),
    ]
    for metric in CURVES:
        cells = []
        for name in names:
            per_seed = [np.mean([v for _, v in sorted(r.scalars[metric].items())][-last:]) for r in groups[name]]
            cells.append(cell(*mean_ci(per_seed), seeds=len(per_seed)))
        lines.append(f"| `{metric}` | " + " | ".join(cells) + " |")
    return [*lines, ""]


def figure_sections(groups: dict[str, list[Run]], out_dir: Path, smooth: int, cutoff: Cutoff) -> list[str]:
    order = list(groups)
    lines = [f"Curves: trailing mean over {smooth} batches per seed, then the mean over seeds with a 95% t band.", ""]
    for number, (name, group) in enumerate(groups.items(), start=1):
        curves = {metric: curve_matrix(group, metric, smooth) for metric in CURVES[:3]}
        figure = f"fig{number}_{name}.png" if number <= 3 else f"curves_{name}.png"  # the paper has Figures 1-3
        heading = f"Figure {number}" if number <= 3 else "Training curves"
        plots.training_figure(out_dir / figure, name, order, curves, len(group))
        lines += [f"## {heading}: {plots.title(name)}", "", f"![{plots.title(name)}]({figure})", ""]
    samples = {name: stable_lengths(group, cutoff) for name, group in groups.items()}
    samples = {name: values for name, values in samples.items() if values.size}
    plots.length_boxplot(out_dir / "fig4_episode_length.png", samples, order, cutoff.label)
    lines += [f"## Figure 4: episode length {cutoff.label}", "", "![episode length](fig4_episode_length.png)", ""]
    for name, values in samples.items():
        q1, median, q3 = np.percentile(values, [25, 50, 75])
        lines.append(
            f"- {plots.title(name)}: median {median:.1f}, quartiles {q1:.1f} to {q3:.1f}, {values.size} batches"
        )
    collisions = {name: curve_matrix(group, "train/collisions_per_episode", smooth) for name, group in groups.items()}
    plots.metric_figure(
        out_dir / "fig5_collisions.png", collisions, order, "Collision rate during training", "collisions per episode"
    )
    return [*lines, "", "## Collisions per episode during training", "", "![collisions](fig5_collisions.png)", ""]


def evaluation_sections(
    runs: Sequence[Run], groups: dict[str, list[Run]], path: Path, files: Sequence[str]
) -> list[str]:
    lines = []
    for eval_file in files:
        missing = [str(r.path) for r in runs if eval_file not in r.evaluations]
        if len(missing) < len(runs):
            if missing:
                raise ConfigError(f"{len(missing)} runs lack {eval_file}, e.g. {missing[0]}; evaluate them all first")
            lines += evaluation_section(groups, eval_file)
    if not lines:
        lines = [
            "## Final evaluation",
            "",
            f"No run has {' or '.join(files)}: run `python -m safedrive.evaluate {path}`.",
        ]
    return lines


def evaluation_section(groups: dict[str, list[Run]], eval_file: str) -> list[str]:
    setups = {
        tuple(run.evaluations[eval_file][key] for key in EVAL_SETUP) for group in groups.values() for run in group
    }
    if len(setups) > 1:
        raise ConfigError(
            f"the runs' {eval_file} files come from different evaluations ({', '.join(EVAL_SETUP)}: "
            f"{'; '.join(map(str, sorted(setups, key=str)))}); evaluate them all with the same options"
        )
    cells, tests = final_table(groups, eval_file)
    first = next(iter(groups.values()))[0].evaluations[eval_file]
    setup = f"{first['episodes']} episodes per run, {first['policy']} policy, {first['backend']} backend"
    return [
        f"## Final evaluation: {first['policy']} policy ({eval_file})",
        "",
        f"{setup}, eval seed {first['eval_seed']}; mean over seeds with a 95% t interval. Every run meets the"
        " same episodes (the same eval seed), so the interval is the spread between the trained policies;"
        " each run's own interval over its episodes is in its evaluation file.",
        "",
        markdown_table(cells),
        "",
        "Welch's two-sided t-test on per-seed values, Holm-Bonferroni over the pairs of each metric:",
        "",
        markdown_tests(tests),
        "",
        "What the policies did: crash attribution (from each crash's last observation) and action shares,"
        " the mean over each variant's runs:",
        "",
        *behaviour(groups, eval_file),
        "",
    ]


def build_report(
    path: Path, out_dir: Path, smooth: int, cutoff: Cutoff, eval_files: Sequence[str], references: Sequence[Path] = ()
) -> str:
    """Writes the figures and ``report.md`` to ``out_dir``; returns the markdown."""
    runs = load_runs(path, eval_files)
    groups = {
        name: sorted((r for r in runs if r.variant == name), key=lambda r: r.seed) for name in variant_order(runs)
    }
    warnings = pooling_warnings(groups)
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = [f"# Report: {path}", "", "| variant | seeds | runs |", "|---|---|---|"]
    lines += [f"| {plots.title(n)} | {', '.join(str(r.seed) for r in g)} | {len(g)} |" for n, g in groups.items()]
    lines += ["", *(f"**Warning:** {warning}." for warning in warnings), *([""] if warnings else [])]
    lines += [
        *training_table(groups, last=5),
        *figure_sections(groups, out_dir, smooth, cutoff),
        *learning_section(groups, out_dir, smooth, read_references(references)),
        *evaluation_sections(runs, groups, path, eval_files),
    ]
    text = "\n".join(lines) + "\n"
    (out_dir / "report.md").write_text(text)
    return text


def main(argv: Sequence[str] | None = None) -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, help="a multirun directory (or one run directory)")
    parser.add_argument("--out", type=Path, help="output directory (default: <path>/report)")
    parser.add_argument("--smooth", type=int, default=3, help="trailing-mean window in batches (default 3; 1 = none)")
    parser.add_argument(
        "--stable-fraction", type=float, default=0.5, help="Figure 4: batches past this share of the frames (0.5)"
    )
    parser.add_argument("--stable-after-episodes", type=int, help="Figure 4: batches past this many episodes instead")
    parser.add_argument(
        "--eval-file",
        action="append",
        help="an evaluation file to tabulate, repeatable (default: each eval*.json file present)",
    )
    parser.add_argument(
        "--reference",
        type=Path,
        action="append",
        default=[],
        help="an eval.json of a reference policy (evaluate --rule), repeatable: a line in the learning curves",
    )
    args = parser.parse_args(argv)
    for reference in args.reference:
        if not reference.is_file():
            parser.error(f"--reference {reference} is not a file")
    if args.smooth < 1:
        parser.error(f"--smooth={args.smooth} is not allowed; --smooth must be >= 1")
    if not 0 <= args.stable_fraction < 1:
        parser.error(f"--stable-fraction={args.stable_fraction} is not allowed; it must be in [0, 1)")
    if args.stable_after_episodes is not None and args.stable_after_episodes < 0:
        parser.error(f"--stable-after-episodes={args.stable_after_episodes} is not allowed; it must be >= 0")
    cutoff = Cutoff(args.stable_fraction, args.stable_after_episodes)
    try:
        text = build_report(
            args.path,
            args.out or args.path / "report",
            args.smooth,
            cutoff,
            args.eval_file or EVAL_FILES,
            args.reference,
        )
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    print(text)


if __name__ == "__main__":
    main()

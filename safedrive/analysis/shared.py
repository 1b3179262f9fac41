"""Crashes shared with a reference policy on the same evaluation episodes, and McNemar's exact test.

Two ``eval.json`` files of ``safedrive.evaluate`` on the same episodes (the same eval seed, episode count,
backend and envs) pair up episode by episode. An episode crashes if it holds at least one collision. A student
that copies its teacher crashes where the teacher does; one that beats it avoids some of the teacher's crashes.
McNemar's exact test asks whether the two policies' crashing episodes differ by more than chance: under the null
hypothesis each discordant episode (one policy crashes, the other does not) is a fair coin.
``safedrive.frontier`` adds the pairs to ``frontier.md`` for each ``--reference`` on the runs' episodes, and each
config's pairs with the baseline's runs (:func:`paired_crashes`): a test per episode where the seeds agree too
closely for a t-test over seeds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from scipy import stats

from safedrive.analysis.stats import holm
from safedrive.training.snapshots import run_label

# what must match for two evaluations to hold the same episodes
SAME_EPISODES = ("eval_seed", "episodes", "backend", "num_envs")


def crashing(evaluation: Mapping[str, Any]) -> list[bool]:
    """Per episode, in ``per_episode`` order: whether it held a collision."""
    return [count > 0 for count in evaluation["per_episode"]["collisions"]]


def mcnemar_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p-value for ``only_a`` and ``only_b`` discordant pairs (1 when there are none).

    Examples:
        >>> mcnemar_p(0, 0), round(mcnemar_p(7, 0), 4), round(mcnemar_p(3, 3), 4)
        (1.0, 0.0156, 1.0)
    """
    if only_a + only_b == 0:
        return 1.0
    return float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue)


def shared_crashes(reference: Mapping[str, Any], run: Mapping[str, Any]) -> dict[str, Any]:
    """The crashing episodes of ``run`` against ``reference``'s: both, the run's alone, the reference's alone,
    and McNemar's p. Raises ``ValueError`` unless the two were evaluated on the same episodes.

    Examples:
        >>> ref = {"eval_seed": 1, "episodes": 4, "backend": "envpool", "num_envs": 2,
        ...        "per_episode": {"collisions": [1, 0, 2, 0]}}
        >>> run = ref | {"per_episode": {"collisions": [1, 1, 0, 0]}}
        >>> {k: v for k, v in shared_crashes(ref, run).items() if k != "p_mcnemar"}
        {'episodes': 4, 'both': 1, 'run_only': 1, 'reference_only': 1, 'neither': 1}
    """
    for key in SAME_EPISODES:
        if reference.get(key) != run.get(key):
            raise ValueError(f"not the same episodes: {key} is {reference.get(key)!r} and {run.get(key)!r}")
    ref, own = crashing(reference), crashing(run)
    if len(ref) != len(own):
        raise ValueError(f"not the same episodes: {len(ref)} and {len(own)} per-episode rows")
    pairs = list(zip(ref, own, strict=True))
    run_only, reference_only = pairs.count((False, True)), pairs.count((True, False))
    return {
        "episodes": len(pairs),
        "both": pairs.count((True, True)),
        "run_only": run_only,
        "reference_only": reference_only,
        "neither": pairs.count((False, False)),
        "p_mcnemar": mcnemar_p(run_only, reference_only),
    }


class Evaluated(Protocol):
    path: Any
    evaluations: dict[str, dict[str, Any]]


def same_episodes(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two evaluations hold the same episodes."""
    return all(a.get(key) == b.get(key) for key in SAME_EPISODES)


def shared_section(
    groups: Mapping[str, Sequence[Evaluated]], eval_file: str, references: Sequence[Mapping[str, Any]]
) -> list[str]:
    """The markdown of :func:`shared_crashes` per run, for each reference evaluated on the runs' episodes
    (nothing for a reference on other episodes)."""
    lines: list[str] = []
    for reference in references:
        rows = [
            (name, run, shared_crashes(reference, run.evaluations[eval_file]))
            for name, group in groups.items()
            for run in group
            if same_episodes(reference, run.evaluations[eval_file])
        ]
        if not rows:
            continue
        lines += [
            f"Crashing episodes against {reference['variant']} (reference) on the same {reference['episodes']} "
            "episodes (McNemar's exact test on the episodes that crash in one only):",
            "",
            "| config | run | both | run only | reference only | McNemar p |",
            "|---|---|---|---|---|---|",
        ]
        for name, run, row in rows:
            lines.append(
                f"| {name} | {run_label(run.path)} | {row['both']} | {row['run_only']} | {row['reference_only']} "
                f"| {row['p_mcnemar']:.3g} |"
            )
        lines.append("")
    return lines


def paired_crashes(baseline: Sequence[Mapping[str, Any]], runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Crashes per episode of a config's runs against the baseline's, on the same episodes: the i-th run of each
    (their seeds in order) paired episode by episode, the pairs pooled over the seeds; McNemar's exact p on the
    pairs that crash on one side only. Raises ``ValueError`` unless each pair of runs holds the same episodes.

    Examples:
        >>> base = {"eval_seed": 1, "episodes": 3, "backend": "gym", "num_envs": 1,
        ...         "per_episode": {"collisions": [1, 1, 0]}}
        >>> safer = base | {"per_episode": {"collisions": [0, 1, 0]}}
        >>> {k: v for k, v in paired_crashes([base, base], [safer, base]).items() if k != "p_mcnemar"}
        {'pairs': 6, 'crashes': 3, 'baseline_crashes': 4, 'only_run': 0, 'only_baseline': 1}
    """
    pairs: list[tuple[bool, bool]] = []
    for base, run in zip(baseline, runs, strict=False):
        if not same_episodes(base, run):
            raise ValueError(
                "not the same episodes: " + ", ".join(f"{k} {base.get(k)!r} {run.get(k)!r}" for k in SAME_EPISODES)
            )
        pairs += list(zip(crashing(base), crashing(run), strict=True))
    only_run, only_baseline = pairs.count((False, True)), pairs.count((True, False))
    return {
        "pairs": len(pairs),
        "crashes": sum(run for _, run in pairs),
        "baseline_crashes": sum(base for base, _ in pairs),
        "only_run": only_run,
        "only_baseline": only_baseline,
        "p_mcnemar": mcnemar_p(only_run, only_baseline),
    }


def paired_section(groups: Mapping[str, Sequence[Evaluated]], eval_file: str, baseline: str | None) -> list[str]:
    """The markdown of :func:`paired_crashes` for each config against ``baseline``, Holm over the configs; nothing
    where a run's evaluation lacks its episodes or holds other episodes than its pair's."""
    if baseline not in groups:
        return []
    evaluations = {
        name: sorted((run.evaluations[eval_file] for run in group), key=lambda e: e.get("train_seed") or 0)
        for name, group in groups.items()
    }
    if not all("per_episode" in evaluation for group in evaluations.values() for evaluation in group):
        return []
    try:
        rows = {
            name: paired_crashes(evaluations[baseline], group)
            for name, group in evaluations.items()
            if name != baseline
        }
    except ValueError:
        return []
    adjusted = holm([row["p_mcnemar"] for row in rows.values()])
    lines = [
        f"Crashing episodes against `{baseline}`, episode by episode (each run paired with the baseline's run of the "
        "same rank by seed, the pairs pooled; McNemar's exact test, Holm over the configs):",
        "",
        "| config | pairs | crashes | baseline's crashes | run's alone | baseline's alone | p | p (Holm) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (name, row), p_holm in zip(rows.items(), adjusted, strict=True):
        lines.append(
            f"| {name} | {row['pairs']} | {row['crashes']} | {row['baseline_crashes']} | {row['only_run']} "
            f"| {row['only_baseline']} | {row['p_mcnemar']:.3g} | {p_holm:.3g} |"
        )
    return [*lines, ""]

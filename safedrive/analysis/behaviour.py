"""What the evaluated policies did, per group of runs: crash attribution and action shares (markdown)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from safedrive.common.metric_names import CRASH_CLASSES as CLASSES


def behaviour(groups: Mapping[str, Sequence[Any]], eval_file: str) -> list[str]:
    """Crash attribution, action shares (the agent's own choices) and the share of steps a shield replaced,
    each the mean over the config's runs."""
    evaluations = [run.evaluations[eval_file] for group in groups.values() for run in group]
    if not all("action_shares" in e and "crash_attribution" in e for e in evaluations):
        return [f"(Some {eval_file} files predate crash attribution and action shares: evaluate again for them.)"]
    actions = list(evaluations[0]["action_shares"])
    head = ["config", "crashes", *(c.replace("_", " ") for c in CLASSES), *actions, "shielded"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, group in groups.items():
        evals = [run.evaluations[eval_file] for run in group]
        crashes = sum(e["crashes"] for e in evals)
        shares = [
            np.mean([e["crash_attribution"].get(c, 0.0) for e in evals if e["crashes"]] or [0.0]) for c in CLASSES
        ]
        acts = [np.mean([e["action_shares"][a] for e in evals]) for a in actions]
        shielded = [e["shielded_share"] for e in evals if e.get("shielded_share") is not None]
        cells = [f"{s:.0%}" for s in shares] + [f"{a:.1%}" for a in acts]
        cells.append(f"{np.mean(shielded):.1%}" if shielded else "-")  # the steps a shield replaced the action
        lines.append(f"| {name} | {crashes} | " + " | ".join(cells) + " |")
    return lines

"""Crashing episodes paired with a reference's on the same episodes (safedrive.analysis.shared, and its section
of frontier.md): McNemar's exact test by hand, and refusals of evaluations that hold other episodes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from safedrive.analysis.runs import Run
from safedrive.analysis.shared import mcnemar_p, shared_crashes, shared_section

DOCS = Path(__file__).resolve().parent / "data" / "references"  # a copy of docs/safety/driver/early/references/
EPISODES = {"eval_seed": 12345, "episodes": 6, "backend": "envpool", "num_envs": 2}


def evaluation(collisions: list[int], **changed: object) -> dict:
    return EPISODES | changed | {"per_episode": {"collisions": collisions}}


def test_mcnemar_by_hand():
    # 5 discordant pairs, all one way: two-sided p = 2 * 0.5 ** 5
    assert mcnemar_p(5, 0) == pytest.approx(2 * 0.5**5)
    # 1 against 4: P(X <= 1) for Binomial(5, 0.5) is 6 / 32, doubled
    assert mcnemar_p(1, 4) == pytest.approx(2 * 6 / 32)
    assert mcnemar_p(2, 2) == pytest.approx(1.0) and mcnemar_p(0, 0) == 1.0


def test_the_pairs_by_hand():
    reference = evaluation([0, 2, 1, 0, 0, 1])
    run = evaluation([1, 1, 0, 0, 3, 1])
    counts = shared_crashes(reference, run)
    assert {k: counts[k] for k in ("both", "run_only", "reference_only", "neither")} == {
        "both": 2,  # episodes 1 and 5
        "run_only": 2,  # episodes 0 and 4
        "reference_only": 1,  # episode 2
        "neither": 1,  # episode 3
    }
    assert counts["p_mcnemar"] == pytest.approx(1.0)  # 2 against 1: P(X <= 1 | 3) = 4 / 8, doubled


def test_a_committed_reference_against_itself():
    reference = json.loads((DOCS / "change_ttc_20.json").read_text())
    counts = shared_crashes(reference, reference)
    crashed = sum(1 for count in reference["per_episode"]["collisions"] if count > 0)
    assert counts["both"] == crashed == round(reference["metrics"]["collision_rate"]["mean"] * 100)
    assert counts["run_only"] == counts["reference_only"] == 0 and counts["p_mcnemar"] == 1.0


@pytest.mark.parametrize("key, value", [("eval_seed", 777), ("episodes", 7), ("backend", "gym"), ("num_envs", 1)])
def test_other_episodes_are_refused(key, value):
    with pytest.raises(ValueError, match=f"not the same episodes: {key} is"):
        shared_crashes(evaluation([0] * 6), evaluation([0] * 6, **{key: value}))


def test_the_frontier_section_pairs_each_run_with_each_reference_on_its_episodes(tmp_path):
    runs = [
        Run(tmp_path / "0_seed1", "kickstart", 1, {}, {"eval.json": evaluation([1, 1, 1, 0, 0, 0])}),
        Run(tmp_path / "1_seed2", "kickstart", 2, {}, {"eval.json": evaluation([0, 1, 0, 0, 0, 0])}),
    ]
    teacher = evaluation([1, 1, 0, 0, 0, 0], variant="teacher")
    elsewhere = evaluation([0] * 6, variant="other", eval_seed=777)  # other episodes: no section
    lines = shared_section({"student": runs}, "eval.json", [teacher, elsewhere])
    assert lines[0].startswith("Crashing episodes against teacher (reference) on the same 6 episodes")
    assert "| student | 0_seed1 | 2 | 1 | 0 | 1 |" in lines and "| student | 1_seed2 | 1 | 0 | 1 | 1 |" in lines
    assert not any("other" in line for line in lines)
    assert shared_section({"student": runs}, "eval.json", [elsewhere]) == []

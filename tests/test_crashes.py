"""safedrive.crashes: crashing episodes paired with a reference's on the same episodes, McNemar's exact test by
hand, and one-line refusals of evaluations that hold other episodes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from safedrive import crashes
from safedrive.analysis.shared import mcnemar_p, shared_crashes

DOCS = Path(__file__).resolve().parents[1] / "docs" / "safety" / "driver" / "early" / "references"
EPISODES = {"eval_seed": 12345, "episodes": 6, "backend": "envpool", "num_envs": 2}


def evaluation(collisions: list[int], **changed: object) -> dict:
    return EPISODES | changed | {"per_episode": {"collisions": collisions}}


def run_dir(root: Path, name: str, collisions: list[int], **changed: object) -> Path:
    run = root / name
    run.mkdir(parents=True)
    torch.save({}, run / "checkpoint.pt")  # what marks a run directory
    (run / "eval.json").write_text(json.dumps(evaluation(collisions, **changed)))
    return run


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


def test_the_cli_prints_a_row_per_run_and_writes_json(tmp_path, capsys):
    reference = tmp_path / "reference.json"
    reference.write_text(json.dumps(evaluation([1, 1, 0, 0, 0, 0])))
    sweep = tmp_path / "sweep"
    run_dir(sweep, "0_seed1", [1, 1, 1, 0, 0, 0])
    run_dir(sweep, "1_seed2", [0, 1, 0, 0, 0, 0])
    out = tmp_path / "shared.json"
    assert crashes.main([str(reference), str(sweep), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"| {sweep / '0_seed1'} | 2 | 1 | 0 | 1 |" in printed
    assert f"| {sweep / '1_seed2'} | 1 | 0 | 1 | 1 |" in printed
    written = json.loads(out.read_text())["runs"]
    assert written[str(sweep / "0_seed1")]["run_only"] == 1 and written[str(sweep / "1_seed2")]["reference_only"] == 1


def test_the_cli_refuses_in_one_line(tmp_path, capsys):
    reference = tmp_path / "reference.json"
    reference.write_text(json.dumps(evaluation([0] * 6)))
    run = run_dir(tmp_path, "run", [0] * 6, eval_seed=777)
    assert crashes.main([str(reference), str(run)]) == 2
    error = capsys.readouterr().err
    assert error == "error: not the same episodes: eval_seed is 12345 and 777\n"
    (run / "eval.json").unlink()
    assert crashes.main([str(reference), str(run)]) == 2
    assert capsys.readouterr().err.startswith("error: --eval=eval.json is not allowed; ")
    with pytest.raises(SystemExit) as info:
        crashes.main([str(tmp_path / "missing.json"), str(run)])
    assert info.value.code == 2

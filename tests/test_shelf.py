"""The shelf of trained drivers: an entry is its run's policy alone, evaluates to the run's numbers, and says how the
run was trained; the committed entries reproduce their page's numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import TINY_ENVPOOL, compose_cfg

from safedrive.config.checkpoint import load_checkpoint
from safedrive.evaluate import main as evaluate
from safedrive.shelf import main as shelf
from safedrive.training.trainer import train

ZOO = Path(__file__).parents[1] / "zoo"
DAGGER = [*TINY_ENVPOOL, "variant=kickstart", "variant.agent.warmup_frames=64", "variant.agent.aggregate=5000"]


def test_an_entry_is_the_policy_alone_and_evaluates_as_its_run(tmp_path, capsys):
    run = tmp_path / "run"
    train(compose_cfg(*DAGGER, "logger=csv"), run)
    ran = evaluate([str(run), "--episodes", "4", "--num-envs", "2"])[0]
    record = shelf([str(run), str(tmp_path / "zoo" / "tiny")])
    entry = tmp_path / "zoo" / "tiny"
    assert capsys.readouterr().out.strip().endswith(f"evaluate: python -m safedrive.evaluate {entry}")
    state, full = load_checkpoint(entry / "checkpoint.pt"), load_checkpoint(run / "checkpoint.pt")
    assert set(state) == {"policy", "config", "frames", "rng", "format"} and "kickstart" in full
    assert (entry / "checkpoint.pt").stat().st_size < (run / "checkpoint.pt").stat().st_size / 5  # no dataset
    assert json.loads((entry / "eval.json").read_text()) == ran
    again = evaluate([str(entry), "--episodes", "4", "--num-envs", "2"])[0]
    assert again["metrics"] == ran["metrics"] and again["per_episode"] == ran["per_episode"]
    assert (record["frames"], record["overrides"], record["wall_seconds"]) == (128, None, None)  # no Hydra, no log


def test_a_refusal_is_one_line_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "taken").mkdir()
    with pytest.raises(SystemExit) as stop:
        shelf([str(tmp_path), str(tmp_path / "taken")])
    assert stop.value.code == 2 and capsys.readouterr().err.strip().endswith("already exists; give a new folder")
    with pytest.raises(SystemExit):
        shelf([str(tmp_path / "nothing"), str(tmp_path / "new")])
    assert (
        capsys.readouterr().err.strip()
        == f"error: run={str(tmp_path / 'nothing')!r}: no checkpoint.pt and config.yaml there"
    )
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize(
    "entry, episodes, seed, quoted",
    [
        ("safe_driver_seed202", 300, 777, (72.5, 7.11)),  # zoo/README.md's and driver.md's numbers
        ("safe_driver/seed1", 100, 12345, (71.2, 8.14)),
        ("refitted_students/seed1", 100, 12345, (72.6, 6.39)),
        ("swerving_teacher_students/seed1", 100, 12345, (71.9, 7.53)),
    ],
)
def test_a_shelved_driver_evaluates_to_its_committed_episodes(entry, episodes, seed, quoted, tmp_path):
    """An entry's eval.json (10 envs) holds each env's episodes in turn; evaluated again on 10 episodes with 10 envs,
    each env plays its first: the committed file's episodes 0, k, 2k, ... (k = episodes / 10), value for value."""
    import shutil

    copy = shutil.copytree(ZOO / entry, tmp_path / "entry")
    committed = json.loads((copy / "eval.json").read_text())
    assert (committed["episodes"], committed["num_envs"], committed["eval_seed"]) == (episodes, 10, seed)
    again = evaluate([str(copy), "--episodes", "10", "--num-envs", "10", "--seed", str(seed)])[0]
    for name, values in again["per_episode"].items():
        assert values == committed["per_episode"][name][:: episodes // 10], name
    metrics = committed["metrics"]
    assert (round(metrics["env_return"]["mean"], 1), round(metrics["collisions_per_100km"]["mean"], 2)) == quoted

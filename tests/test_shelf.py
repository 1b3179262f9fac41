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


def test_the_shelved_safe_driver_evaluates_to_its_pages_episodes(tmp_path):
    """zoo/safe_driver_seed202's eval.json (300 episodes, 10 envs, eval seed 777) holds each env's 30 episodes in turn;
    evaluated again on 10 episodes, 10 envs, each env plays its first: the committed file's episodes 0, 30, ..., 270."""
    import shutil

    entry = shutil.copytree(ZOO / "safe_driver_seed202", tmp_path / "entry")
    committed = json.loads((entry / "eval.json").read_text())
    assert (committed["episodes"], committed["num_envs"], committed["eval_seed"]) == (300, 10, 777)
    again = evaluate([str(entry), "--episodes", "10", "--num-envs", "10", "--seed", "777"])[0]
    for name, values in again["per_episode"].items():
        assert values == committed["per_episode"][name][::30], name
    assert committed["metrics"]["collisions_per_100km"]["mean"] == pytest.approx(7.11, abs=0.005)
    assert committed["metrics"]["env_return"]["mean"] == pytest.approx(72.47, abs=0.005)

"""Training end to end: determinism in-process, and a real Hydra multirun in a subprocess."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch
from conftest import FAST, TINY_PPO, compose_cfg

from safedrive.training.logs import wandb_steps
from safedrive.training.trainer import train


def first_iteration(tmp_path: Path, seed: int, name: str) -> dict[str, float]:
    cfg = compose_cfg(*FAST, *TINY_PPO, "variant=hard", f"seed={seed}", "logger=none", "progress=false")
    history = train(cfg, tmp_path / name)
    assert len(history) == 1
    return history[0]


def test_same_seed_same_numbers_other_seed_different(tmp_path):
    keys = ["train/reward", "train/env_return", "train/speed", "loss/objective", "loss/critic", "loss/entropy"]
    first = first_iteration(tmp_path, 7, "a")
    again = first_iteration(tmp_path, 7, "b")
    other = first_iteration(tmp_path, 8, "c")
    assert {k: first[k] for k in keys} == {k: again[k] for k in keys}
    assert any(first[k] != other[k] for k in keys)
    ckpt_a = torch.load(tmp_path / "a" / "checkpoint.pt", weights_only=True)
    ckpt_b = torch.load(tmp_path / "b" / "checkpoint.pt", weights_only=True)
    for name, tensor in ckpt_a["policy"].items():
        torch.testing.assert_close(tensor, ckpt_b["policy"][name], rtol=0, atol=0)


def read_scalars(path: Path) -> list[tuple[int, float]]:
    with path.open() as handle:
        return [(int(step), float(value)) for step, value in csv.reader(handle)]


@pytest.mark.slow
def test_multirun_sweep_writes_csv_wandb_and_checkpoints_per_run(sweep_dir):
    runs = sorted((p for p in sweep_dir.iterdir() if p.is_dir()), key=lambda p: int(p.name.split("_")[0]))
    names = [
        f"{i}_{v}_seed{s}" for i, (v, s) in enumerate((v, s) for v in ("baseline", "soft", "hard") for s in (1, 2))
    ]
    assert [p.name for p in runs] == names

    expected = {
        "train/reward", "train/env_reward", "train/episode_return", "train/env_return", "train/episode_length",
        "train/collisions_per_episode", "train/deviations_per_episode", "train/speed", "train/episodes",
        "train/collisions_per_100km",
        "loss/objective", "loss/critic", "loss/entropy", "loss/policy_entropy", "loss/kl_approx",
        "loss/clip_fraction", "optim/lr", "perf/fps", "frames",
    }  # fmt: skip
    wandb_ids = set()
    for run in runs:
        scalars = run / "csv" / "scalars"
        assert {str(p.relative_to(scalars).with_suffix("")) for p in scalars.rglob("*.csv")} == expected
        steps = [step for step, _ in read_scalars(run / "csv" / "scalars" / "train" / "env_return.csv")]
        assert steps == [64, 128]
        lengths = read_scalars(run / "csv" / "scalars" / "train" / "episode_length.csv")
        assert all(1 <= value <= 20 for _, value in lengths)
        offline = list((run / "wandb").glob("offline-run-*"))
        assert len(offline) == 1 and wandb_steps(run) == [64, 128]  # wandb's step is the frame count
        wandb_ids.add(offline[0].name.rsplit("-", 1)[-1])
        config = (run / "config.yaml").read_text()
        assert "${" not in config and "name: envpool" in config
        ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
        assert set(ckpt) == {
            "policy",
            "critic",
            "optimizer",
            "config",
            "frames",
            "rng",
            "history",
            "complete",
            "format",
        }
        assert [step for step, _ in ckpt["history"]] == [64, 128] and ckpt["complete"]
        assert ckpt["frames"] == 128 and ckpt["config"]["variant"]["name"] == run.name.split("_")[1]
    assert len(wandb_ids) == 6


@pytest.mark.slow
def test_two_workers_train_and_are_deterministic(tmp_path):
    overrides = [*FAST, *TINY_PPO, "variant=soft", "backend.num_workers=2", "logger=none", "progress=false"]
    runs = [train(compose_cfg(*overrides, "seed=3"), tmp_path / name)[0] for name in ("a", "b")]
    assert runs[0] == {**runs[1], "perf/fps": runs[0]["perf/fps"]}
    assert runs[0]["frames"] == 64 and runs[0]["train/episodes"] >= 1

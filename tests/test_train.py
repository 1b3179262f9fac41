"""Training end to end: determinism in-process, and a real Hydra multirun in a subprocess."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import torch
from conftest import FAST, TINY_PPO, compose_cfg

from safedrive.train import train

REPO = Path(__file__).resolve().parent.parent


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


def test_multirun_sweep_writes_csv_wandb_and_checkpoints_per_run(tmp_path):
    command = [
        sys.executable,
        "-m",
        "safedrive.train",
        "-m",
        "variant=baseline,soft,hard",
        "backend.num_envs=4",
        "env.config.duration=20",
        "ppo.total_frames=128",
        "ppo.frames_per_batch=64",
        "ppo.minibatch_size=32",
        "ppo.num_epochs=2",
        "progress=false",
    ]
    env = {**os.environ, "WANDB_SILENT": "true"}
    result = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]

    sweeps = list((tmp_path / "outputs" / "multirun").iterdir())
    assert len(sweeps) == 1
    runs = sorted(p for p in sweeps[0].iterdir() if p.is_dir())
    assert [p.name for p in runs] == ["0_baseline_seed42", "1_soft_seed42", "2_hard_seed42"]

    expected = {
        "train/reward", "train/env_reward", "train/episode_return", "train/env_return", "train/episode_length",
        "train/collisions_per_episode", "train/deviations_per_episode", "train/speed", "train/episodes",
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
        assert len(offline) == 1 and any(offline[0].glob("*.wandb"))
        wandb_ids.add(offline[0].name.rsplit("-", 1)[-1])
        config = (run / "config.yaml").read_text()
        assert "${" not in config and "name: envpool" in config
        ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
        assert set(ckpt) == {"policy", "critic", "optimizer", "config", "frames"}
        assert ckpt["frames"] == 128 and ckpt["config"]["variant"]["name"] == run.name.split("_")[1]
    assert len(wandb_ids) == 3


def test_two_workers_train_and_are_deterministic(tmp_path):
    overrides = [*FAST, *TINY_PPO, "variant=soft", "backend.num_workers=2", "logger=none", "progress=false"]
    runs = [train(compose_cfg(*overrides, "seed=3"), tmp_path / name)[0] for name in ("a", "b")]
    assert runs[0] == {**runs[1], "perf/fps": runs[0]["perf/fps"]}
    assert runs[0]["frames"] == 64 and runs[0]["train/episodes"] >= 1

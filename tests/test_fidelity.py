"""The fidelity comparison on a small sample, and its confidence intervals by hand."""

from __future__ import annotations

import pickle

import pytest
import torch
from conftest import compose_cfg, plain

from safedrive.envs.backends.envpool import EnvPoolBackend
from safedrive.envs.backends.gym import GymBackend
from safedrive.fidelity import METRICS, compare, markdown
from safedrive.policies.reference import ConstantPolicy, RandomPolicy


def test_both_backends_agree_on_a_small_sample(capsys):
    env_cfg = plain(compose_cfg("env.id=highway-fast-v0", "env.config.duration=20").env)
    backends = {
        "gym": GymBackend(name="gym", num_workers=1),
        "envpool": EnvPoolBackend(name="envpool", num_envs=1, num_threads=1),
    }
    policies = {"idle": ConstantPolicy(1), "random": RandomPolicy(0)}
    rows = compare(env_cfg, backends, policies, count=12, seed=0)
    assert [(r["policy"], r["metric"]) for r in rows] == [(p, m) for p in policies for m in METRICS]
    for row in rows:
        assert row["gym episodes"] == row["envpool episodes"] == 12
        for backend in backends:
            mean, low, high = row[backend]
            assert low <= mean <= high
        if row["metric"] in ("episode length", "mean speed (m/s)", "reward per step"):
            assert row["overlap"], row
    speed = next(r for r in rows if r["metric"] == "mean speed (m/s)")
    assert 15 < speed["gym"][0] < 35 and 15 < speed["envpool"][0] < 35
    table = markdown(rows, list(backends))
    assert table.count("\n") == len(rows) + 1 and "| idle | crash rate |" in table
    progress = capsys.readouterr().err  # one bar per policy and backend, with the episodes done
    for policy in policies:
        for backend in backends:
            assert f"{policy} ({backend}): 100%" in progress and "12/12" in progress


def test_a_trained_checkpoint_loads_as_a_deterministic_policy(tmp_path):
    from conftest import TINY_PPO
    from tensordict import TensorDict

    from safedrive.policies.reference import load_policy
    from safedrive.training.trainer import train

    cfg = compose_cfg("backend.num_envs=4", *TINY_PPO, "logger=none", "progress=false")
    train(cfg, tmp_path / "run")
    policy = load_policy(tmp_path / "run" / "checkpoint.pt")
    td = TensorDict({"observation": torch.randn(6, 70)}, [6])
    first, again = policy(td.clone())["action"], policy(td.clone())["action"]
    assert first.shape == (6,) and torch.equal(first, again)
    assert torch.equal(first, policy(td.clone())["logits"].argmax(-1))
    copied = pickle.loads(pickle.dumps(policy))  # what a --gym-workers process receives
    assert torch.equal(copied(td.clone())["action"], first)


def test_fidelity_cli_rejects_a_missing_checkpoint(tmp_path, capsys):
    from safedrive.fidelity import main

    with pytest.raises(SystemExit):
        main(["--checkpoint", str(tmp_path / "nope.pt")])
    assert "is not a file" in capsys.readouterr().err


def test_gym_episodes_spread_over_worker_processes():
    """Two worker processes: 3 + 2 whole episodes, the workers play different episodes, and the same seed
    plays the same ones again."""
    from functools import partial

    from safedrive.analysis.episodes import run_episodes
    from safedrive.envs.factory import make_env

    env_cfg = plain(compose_cfg("env.id=highway-fast-v0", "env.config.duration=20").env)
    env_fn = partial(make_env, env_cfg, GymBackend(name="gym", num_workers=1))
    spread, steps = run_episodes(env_fn, ConstantPolicy(1), 5, num_envs=2, seed=3, processes=True)
    again, _ = run_episodes(env_fn, ConstantPolicy(1), 5, num_envs=2, seed=3, processes=True)
    assert spread.shape == (5,) and bool(spread["done"].all())
    assert int(spread["step_count"].sum()) == steps.numel()  # every step of the 5 episodes, none after
    assert not torch.equal(spread["observation"][3], spread["observation"][0])  # worker 1's first, worker 0's
    assert torch.equal(spread["observation"], again["observation"])

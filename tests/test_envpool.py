"""The envpool backend: specs, the rebuilt features checked against the gym backend, partial resets, seeds."""

from __future__ import annotations

import pytest
import torch
from conftest import FAST, TINY_PPO, compose_cfg, env_of, plain, variant_road
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from safedrive.config.variants import registry
from safedrive.envs.backends._envpool_env import EnvPoolHighwayEnv, add_headings, lane_position
from safedrive.training.trainer import train

ENVPOOL = ["backend=envpool", "backend.num_envs=4", "backend.num_threads=1"]


def envpool_env(*overrides: str):
    cfg = compose_cfg(*ENVPOOL, *overrides)
    return env_of(cfg)


@pytest.mark.parametrize("variant", list(registry()))
def test_envpool_env_passes_check_env_specs(variant):
    if variant_road(variant, "envpool") is None:
        pytest.skip(f"variant={variant} drives a road that EnvPool lacks (tests/test_config.py refuses it)")
    env = envpool_env(f"variant={variant}")
    assert env.batch_size == (4,)
    check_env_specs(env, seed=0)


def gym_states(steps: int = 40):
    """Real gym-backend states: raw 10x7 observations and the reader's lateral offsets, random actions."""
    env = env_of(compose_cfg(*FAST), seed=3)
    rollout = env.rollout(steps, break_when_any_done=False)
    return rollout["next", "observation"].view(-1, 10, 7), rollout["next", "lateral_offset"].squeeze(-1)


def test_rebuilt_headings_match_the_gym_backends_true_cos_sin():
    obs, _ = gym_states()
    rebuilt = add_headings(obs[..., :5])
    present = obs[..., 0] > 0
    assert present.sum() > 100
    torch.testing.assert_close(rebuilt[..., 5:][present], obs[..., 5:][present], atol=1e-4, rtol=0)
    assert (rebuilt[..., 5:][~present] == 0).all()
    # headings are not all trivial: some vehicles change lanes
    assert (obs[..., 6][present].abs() > 1e-3).any()


def test_rebuilt_lateral_offset_matches_the_gym_reader():
    obs, offsets = gym_states()
    _, rebuilt = lane_position(obs[..., :5], lanes=3)
    torch.testing.assert_close(rebuilt, offsets, atol=1e-3, rtol=0)
    assert (offsets.abs() > 0.05).any()


def test_partial_reset_resets_only_the_masked_envs():
    env = envpool_env()
    env.set_seed(0)
    td = env.reset()
    for _ in range(3):
        td = env.step_mdp(env.step(td.set("action", torch.full((4,), 1))))
    assert td["step_count"].squeeze(-1).tolist() == [3, 3, 3, 3]
    before = td["observation"].clone()
    td.set("_reset", torch.tensor([[True], [False], [True], [False]]))
    after = env.reset(td)
    assert after["step_count"].squeeze(-1).tolist() == [0, 3, 0, 3]
    torch.testing.assert_close(after["observation"][[1, 3]], before[[1, 3]])
    assert not torch.equal(after["observation"][0], before[0])


def test_same_seed_same_rollout_other_seed_different():
    def rollout(seed: int) -> TensorDict:
        env = EnvPoolHighwayEnv("highway-v0", plain(compose_cfg().env.config), num_envs=2, seed=seed)
        torch.manual_seed(0)
        return env.rollout(20, break_when_any_done=False)

    first, again, other = rollout(1), rollout(1), rollout(2)
    assert torch.equal(first["next", "observation"], again["next", "observation"])
    assert not torch.equal(first["next", "observation"], other["next", "observation"])


def test_training_runs_unchanged_on_envpool_and_is_deterministic(tmp_path):
    cfg = compose_cfg(*ENVPOOL, *TINY_PPO, "variant=hard", "logger=none", "progress=false")
    first, again = (train(cfg, tmp_path / name)[-1] for name in ("a", "b"))
    assert first["frames"] == 64 and first["train/episodes"] >= 1
    assert first == {**again, "perf/fps": first["perf/fps"]}

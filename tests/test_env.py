"""The transformed highway env: specs (single, serial, parallel), entries, safety signals, collector resets."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
import torch
from conftest import FAST, compose_cfg, env_of, variant_road
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from safedrive.config.variants import registry
from safedrive.envs.backends._gym_signals import HighwaySafetyReader

VARIANTS = list(registry())  # every variant of conf/variant/


def env_fn(*overrides: str):
    cfg = compose_cfg(*FAST, *overrides)
    return partial(env_of, cfg)


@pytest.mark.parametrize("variant", VARIANTS)
def test_single_env_passes_check_env_specs(variant):
    road = variant_road(variant, "gym")  # a variant of one road only: on that road
    env = env_of(compose_cfg("backend=gym", "backend.num_workers=1", *road, f"variant={variant}")) if road else None
    env = env or env_fn(f"variant={variant}")()
    check_env_specs(env, seed=0)
    env.close()


def test_serial_env_passes_check_env_specs():
    env = SerialEnv(2, env_fn("variant=hard"))
    check_env_specs(env, seed=0)
    env.close()


@pytest.mark.slow
def test_parallel_env_passes_check_env_specs():
    blend = "variant.transforms.reward_blend"
    env = ParallelEnv(2, env_fn("variant=soft", f"{blend}.count=cumulative"), mp_start_method="spawn")
    check_env_specs(env, seed=0)
    env.close()


def test_entries_shapes_and_the_flat_observation_layout():
    env = env_fn("variant=hard")()
    td = env.reset()
    assert td["observation"].shape == (70,) and td["observation"].dtype == torch.float32
    raw = env.base_env._env.unwrapped.observation_type.observe()
    assert raw.shape == (10, 7)
    np.testing.assert_allclose(td["observation"].numpy(), raw.reshape(-1), rtol=1e-6)
    assert td["observation"][0] == 1.0  # the ego's presence flag, first of the 7 features
    for key in ("n_col", "n_dev", "episode_collision", "episode_deviation", "step_count"):
        assert td[key].dtype == torch.int64 and td[key].item() == 0
    step = env.rand_step(td)["next"]
    for key in ("collision", "deviation"):
        assert step[key].dtype == torch.bool and step[key].shape == (1,)
    assert step["speed"].item() > 0
    assert step["env_reward"].shape == step["reward"].shape
    assert env.reward_key == "reward"
    env.close()


def test_unshaped_reward_is_kept_while_the_soft_variant_shapes_reward():
    env = env_fn("variant=soft", "variant.transforms.reward_blend.alpha=0.5")()
    env.set_seed(0)
    rollout = env.rollout(10)
    step = rollout["next"]
    penalty = 3.0 * step["collision"].float() + 1.0 * step["deviation"].float()
    torch.testing.assert_close(step["reward"], 0.5 * step["env_reward"] - 0.5 * penalty)
    torch.testing.assert_close(step["episode_env_reward"][-1], step["env_reward"].sum(0))
    env.close()


@pytest.mark.parametrize(
    "mode, lateral, threshold, expected",
    [("road", 0.0, 1.0, False), ("road", 30.0, 1.0, True), ("lateral", 1.5, 1.0, True), ("lateral", 0.5, 1.0, False)],
)
def test_deviation_definitions(mode, lateral, threshold, expected):
    base = env_fn()().base_env
    base.reset()
    ego = base._env.unwrapped.vehicle
    ego.position = ego.lane.position(ego.lane.local_coordinates(ego.position)[0], lateral)
    reader = HighwaySafetyReader(base._env, mode, threshold)
    td = reader({}, TensorDict({}, []))
    assert td["deviation"].item() is expected
    assert td["lateral_offset"].item() == pytest.approx(lateral, abs=1e-6)
    assert td["collision"].item() is False


def test_unknown_deviation_mode_is_rejected():
    with pytest.raises(ValueError, match="deviation='offroad'"):
        HighwaySafetyReader(None, "offroad")


def test_collector_resets_batched_envs_where_safety_terminate_ends_episodes():
    # A deviation is any lateral offset > 0.2 m: lane changes end episodes through SafetyTerminate
    # while highway-env itself would go on; the collector must reset exactly those sub-envs.
    fn = env_fn(
        "variant=hard",
        "env.deviation=lateral",
        "env.max_lateral_offset=0.2",
        "variant.transforms.safety_terminate.max_deviations=1",
    )
    collector = Collector(SerialEnv(2, fn), None, frames_per_batch=80, total_frames=80)
    collector.set_seed(0)
    data = next(iter(collector))
    collector.shutdown()
    assert data.shape == (2, 40)
    step = data["next"]
    assert (step["done"] | ~step["terminated"]).all()
    by_safety = step["terminated"] & (step["n_dev"] >= 1) & ~step["collision"]
    assert by_safety.any()
    ended = step["done"][:, :-1].squeeze(-1)
    following = data[:, 1:]
    for key in ("step_count", "n_dev", "n_col", "episode_env_reward"):
        assert (following[key][ended] == 0).all(), key
        assert (following[key][~ended] == step[key][:, :-1][~ended]).all(), key
    # the two sub-envs do not end together: these were partial resets
    assert (step["done"][0] != step["done"][1]).any()

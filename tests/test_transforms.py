"""The safety transforms against hand-computed numbers, on bare tensordicts (no env)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from transforms import EpisodeSum, KeepReward, RewardBlend, SafetyTerminate, ScalarInfoReader


def col(*values) -> torch.Tensor:
    """A batch of per-env scalars shaped like env entries: [B, 1]."""
    return torch.tensor(values).unsqueeze(-1)


def start(transform, batch: int) -> TensorDict:
    """The root tensordict right after a full reset."""
    return transform._reset(TensorDict({}, [batch]), TensorDict({"done": col(*[False] * batch)}, [batch]))


def step_td(reward, collision, deviation, done=None, terminated=None, truncated=None) -> TensorDict:
    batch = len(reward)
    flags = {
        "done": done or [False] * batch,
        "terminated": terminated or [False] * batch,
        "truncated": truncated or [False] * batch,
    }
    return TensorDict(
        {
            "reward": col(*map(float, reward)),
            "collision": col(*collision),
            "deviation": col(*deviation),
            **{key: col(*value) for key, value in flags.items()},
        },
        [batch],
    )


def advance(transform, root: TensorDict, step: TensorDict) -> tuple[TensorDict, TensorDict]:
    """One env step: the transform writes ``step``; its counters become the next root."""
    out = transform._step(root, step)
    return out, TensorDict({key: out[key] for key in transform.out_keys}, root.batch_size)


# ---------------------------------------------------------------------------------------------- RewardBlend


def test_blend_step_mode_matches_formula():
    blend = RewardBlend(alpha=0.3, collision_penalty=3.0, deviation_penalty=1.0)
    out, _ = advance(
        blend,
        start(blend, 4),
        step_td([1.0, 0.5, 0.2, 0.0], collision=[False, True, False, True], deviation=[False, False, True, True]),
    )
    # (1 - 0.3) r - 0.3 (3 n_col + 1 n_dev)
    expected = [0.7 * 1.0, 0.7 * 0.5 - 0.9, 0.7 * 0.2 - 0.3, 0.0 - 0.3 * 4.0]
    assert out["reward"].squeeze(-1).tolist() == pytest.approx(expected)


def test_blend_cumulative_mode_keeps_charging_past_events():
    blend = RewardBlend(alpha=0.5, collision_penalty=2.0, deviation_penalty=1.0, count="cumulative")
    root = start(blend, 1)
    rewards = []
    for collision, deviation in [(False, True), (False, False), (True, False), (False, True)]:
        out, root = advance(blend, root, step_td([1.0], [collision], [deviation]))
        rewards.append(out["reward"].item())
    # running (n_col, n_dev): (0,1) (0,1) (1,1) (1,2); r = 0.5 * 1 - 0.5 * (2 n_col + n_dev)
    assert rewards == pytest.approx([0.0, 0.0, -1.0, -1.5])
    assert (root["blend_n_col"].item(), root["blend_n_dev"].item()) == (1, 2)


def test_blend_step_mode_charges_each_event_once():
    blend = RewardBlend(alpha=0.5, collision_penalty=2.0, deviation_penalty=1.0, count="step")
    root = start(blend, 1)
    rewards = []
    for deviation in [True, False, False]:
        out, root = advance(blend, root, step_td([1.0], [False], [deviation]))
        rewards.append(out["reward"].item())
    assert rewards == pytest.approx([0.0, 0.5, 0.5])


def test_blend_alpha_zero_is_identity():
    blend = RewardBlend(alpha=0.0, collision_penalty=3.0, deviation_penalty=1.0)
    out, _ = advance(blend, start(blend, 2), step_td([0.25, 0.75], [True, False], [True, True]))
    assert out["reward"].squeeze(-1).tolist() == pytest.approx([0.25, 0.75])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"alpha": 1.0},
        {"alpha": -0.1},
        {"collision_penalty": -1.0},
        {"deviation_penalty": -0.5},
        {"count": "episode"},
    ],
)
def test_blend_rejects_bad_arguments(kwargs):
    args = {"alpha": 0.3, "collision_penalty": 3.0, "deviation_penalty": 1.0, **kwargs}
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        RewardBlend(**args)


# ------------------------------------------------------------------------------------------ SafetyTerminate


def hard(**kwargs) -> SafetyTerminate:
    args = {
        "max_collisions": 1,
        "max_deviations": None,
        "collision_penalty": 10.0,
        "deviation_penalty": 4.0,
        "safe_bonus": 3.0,
    }
    return SafetyTerminate(**{**args, **kwargs})


def test_terminates_exactly_at_the_collision_threshold():
    transform = hard(max_collisions=2)
    root = start(transform, 1)
    out, root = advance(transform, root, step_td([0.5], [True], [False]))
    assert not out["terminated"].item() and not out["done"].item()
    assert out["reward"].item() == pytest.approx(0.5)
    out, root = advance(transform, root, step_td([0.5], [False], [False]))
    assert not out["done"].item()
    out, root = advance(transform, root, step_td([0.5], [True], [False]))
    assert out["terminated"].item() and out["done"].item()
    assert out["reward"].item() == pytest.approx(0.5 - 10.0)
    assert root["n_col"].item() == 2


def test_deviation_threshold_and_both_penalties_on_the_same_step():
    transform = hard(max_deviations=1)
    out, _ = advance(
        transform,
        start(transform, 3),
        step_td([1.0, 1.0, 1.0], collision=[True, False, True], deviation=[False, True, True]),
    )
    assert out["terminated"].squeeze(-1).tolist() == [True, True, True]
    assert out["done"].squeeze(-1).tolist() == [True, True, True]
    assert out["reward"].squeeze(-1).tolist() == pytest.approx([1.0 - 10.0, 1.0 - 4.0, 1.0 - 14.0])


def test_disabled_deviation_threshold_never_terminates():
    transform = hard(max_deviations=None)
    root = start(transform, 1)
    for _ in range(5):
        out, root = advance(transform, root, step_td([1.0], [False], [True]))
        assert not out["done"].item()
        assert out["reward"].item() == pytest.approx(1.0)
    assert root["n_dev"].item() == 5


def test_safe_bonus_only_on_clean_time_limit_ends():
    transform = hard(max_collisions=2)
    root = start(transform, 4)
    # env 1 collides once (below the threshold) early in the episode
    _, root = advance(transform, root, step_td([0.0] * 4, [False, True, False, False], [False] * 4))
    out, _ = advance(
        transform,
        root,
        step_td(
            [0.5] * 4,
            collision=[False, False, False, False],
            deviation=[False, False, False, False],
            done=[True, True, True, False],
            terminated=[False, False, True, False],
            truncated=[True, True, False, False],
        ),
    )
    # 0: clean time-limit end -> bonus; 1: earlier collision -> none; 2: env terminated -> none; 3: running
    assert out["reward"].squeeze(-1).tolist() == pytest.approx([3.5, 0.5, 0.5, 0.5])


def test_no_safe_bonus_when_the_threshold_is_hit_on_the_last_step():
    transform = hard()
    out, _ = advance(transform, start(transform, 1), step_td([0.5], [True], [False], done=[True], truncated=[True]))
    assert out["reward"].item() == pytest.approx(0.5 - 10.0)
    assert out["terminated"].item()


def test_a_deviation_below_threshold_voids_the_bonus():
    transform = hard(max_deviations=3)
    root = start(transform, 1)
    _, root = advance(transform, root, step_td([0.0], [False], [True]))
    out, _ = advance(transform, root, step_td([0.5], [False], [False], done=[True], truncated=[True]))
    assert out["reward"].item() == pytest.approx(0.5)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"max_collisions": 0}, "max_collisions"),
        ({"max_deviations": 0}, "max_deviations"),
        ({"collision_penalty": -10.0}, "collision_penalty"),
        ({"deviation_penalty": -1.0}, "deviation_penalty"),
        ({"safe_bonus": -3.0}, "safe_bonus"),
    ],
)
def test_safety_terminate_rejects_bad_arguments(kwargs, key):
    with pytest.raises(ValueError, match=key):
        hard(**kwargs)


# --------------------------------------------------------------------------------- counters and partial resets


@pytest.mark.parametrize(
    "transform, keys",
    [
        (hard(max_collisions=5), ("n_col", "n_dev")),
        (RewardBlend(0.3, 3.0, 1.0, count="cumulative"), ("blend_n_col", "blend_n_dev")),
    ],
)
def test_counters_reset_only_where_reset_is_true(transform, keys):
    n_col, n_dev = keys
    root = start(transform, 3)
    for _ in range(2):
        _, root = advance(transform, root, step_td([0.0] * 3, [True, True, False], [True, False, True]))
    assert root[n_col].squeeze(-1).tolist() == [2, 2, 0]
    assert root[n_dev].squeeze(-1).tolist() == [2, 0, 2]
    root.set("_reset", col(False, True, True))
    after = transform._reset(root, TensorDict({"done": col(False, False, False)}, [3]))
    assert after[n_col].squeeze(-1).tolist() == [2, 0, 0]
    assert after[n_dev].squeeze(-1).tolist() == [2, 0, 0]


def test_step_mode_blend_keeps_no_state_and_the_two_transforms_keep_their_own():
    step_blend = RewardBlend(0.3, 3.0, 1.0)
    assert "blend_n_col" not in step_blend._reset(TensorDict({}, [2]), TensorDict({"done": col(False, False)}, [2]))
    both = [RewardBlend(0.3, 3.0, 1.0, count="cumulative"), hard(max_collisions=2)]
    roots = [start(t, 1) for t in both]
    for transform, root in zip(both, roots, strict=True):
        _, root = advance(transform, root, step_td([0.0], [True], [False]))
    assert set(both[0].out_keys).isdisjoint(both[1].out_keys)


def test_episode_sum_counts_events_and_sums_floats():
    events = EpisodeSum(["collision"], dtype=torch.int64)
    returns = EpisodeSum(["reward"])
    assert events.out_keys == ["episode_collision"] and returns.out_keys == ["episode_reward"]
    roots = [start(events, 2), start(returns, 2)]
    for reward, collision in [((0.5, 1.0), (True, False)), ((0.25, 0.0), (True, True))]:
        step = TensorDict({"reward": col(*reward), "collision": col(*collision)}, [2])
        roots = [advance(t, r, step.clone())[1] for t, r in zip((events, returns), roots, strict=True)]
    assert roots[0]["episode_collision"].squeeze(-1).tolist() == [2, 1]
    assert roots[0]["episode_collision"].dtype == torch.int64
    assert roots[1]["episode_reward"].squeeze(-1).tolist() == pytest.approx([0.75, 1.0])


def test_stateful_transforms_refuse_stored_data():
    with pytest.raises(NotImplementedError, match="per-episode state"):
        hard()(TensorDict({}, []))


def test_keep_reward_copies_not_aliases():
    step = TensorDict({"reward": col(0.5)}, [1])
    out = KeepReward()._step(TensorDict({}, [1]), step)
    out["reward"].mul_(0.0)
    assert out["env_reward"].item() == 0.5


def test_scalar_info_reader_handles_python_scalars_and_missing_keys():
    reader = ScalarInfoReader({"crashed": torch.bool, "speed": torch.float32, "lane": torch.int64})
    td = reader({"crashed": True, "speed": 27.5}, TensorDict({}, []))
    assert td["crashed"].tolist() == [True]
    assert td["speed"].tolist() == [27.5]
    assert td["lane"].tolist() == [0]
    assert reader.info_spec["crashed"].is_in(td["crashed"])
    assert reader.info_spec["speed"].shape == torch.Size([1])

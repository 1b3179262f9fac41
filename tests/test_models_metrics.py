"""Networks as Table 1 specifies them, and the per-iteration statistics computed by hand."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from safedrive.models.networks import make_actor, make_critic
from safedrive.training.metrics import batch_metrics

TABLE_1 = {"name": "mlp", "hidden_sizes": [128, 64], "activation": "relu"}


def linear_shapes(module: nn.Module) -> list[tuple[int, int]]:
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, nn.Linear)]


def test_separate_mlps_128_64_relu_and_a_categorical_policy():
    actor = make_actor(70, 5, TABLE_1)
    critic = make_critic(70, TABLE_1)
    assert linear_shapes(actor) == [(70, 128), (128, 64), (64, 5)]
    assert linear_shapes(critic) == [(70, 128), (128, 64), (64, 1)]
    assert any(isinstance(m, nn.ReLU) for m in actor.modules())
    assert not set(map(id, actor.parameters())) & set(map(id, critic.parameters()))
    td = actor(TensorDict({"observation": torch.randn(32, 70)}, [32]))
    assert td["action"].shape == (32,) and td["action"].dtype == torch.int64
    assert ((td["action"] >= 0) & (td["action"] < 5)).all()
    torch.testing.assert_close(
        td["action_log_prob"], torch.log_softmax(td["logits"], -1).gather(-1, td["action"][:, None]).squeeze(-1)
    )
    assert critic(td)["state_value"].shape == (32, 1)


def test_batch_metrics_by_hand():
    col = lambda *v: torch.tensor(v).unsqueeze(-1)  # noqa: E731
    data = TensorDict(
        {
            "next": TensorDict(
                {
                    "reward": col(1.0, 0.0, -9.0, 0.5),
                    "env_reward": col(1.0, 0.0, 0.5, 0.5),
                    "speed": col(20.0, 22.0, 24.0, 26.0),
                    "done": col(False, True, True, False),
                    "episode_reward": col(1.0, 1.0, -8.5, 0.5),
                    "episode_env_reward": col(1.0, 1.0, 1.5, 0.5),
                    "step_count": col(1, 2, 2, 1),
                    "episode_collision": col(0, 0, 1, 0),
                    "episode_deviation": col(0, 1, 1, 0),
                    "episode_speed": col(20.0, 42.0, 48.0, 26.0),
                },
                [4],
            )
        },
        [4],
    )
    m = batch_metrics(data)
    assert m["train/reward"] == pytest.approx(-7.5 / 4)
    assert m["train/env_reward"] == pytest.approx(0.5)
    assert m["train/speed"] == pytest.approx(23.0)
    assert m["train/episodes"] == 2
    assert m["train/episode_return"] == pytest.approx((1.0 - 8.5) / 2)
    assert m["train/env_return"] == pytest.approx(1.25)
    assert m["train/episode_length"] == pytest.approx(2.0)
    assert m["train/collisions_per_episode"] == pytest.approx(0.5)
    assert m["train/deviations_per_episode"] == pytest.approx(1.0)
    assert m["train/collisions_per_100km"] == pytest.approx(1 / (42.0 + 48.0) * 1e5)  # 1 crash in 90 m


def test_batch_metrics_leave_out_episode_means_when_no_episode_ended():
    data = TensorDict(
        {
            "next": TensorDict(
                {
                    "reward": torch.ones(3, 1),
                    "env_reward": torch.ones(3, 1),
                    "speed": torch.ones(3, 1),
                    "done": torch.zeros(3, 1, dtype=torch.bool),
                },
                [3],
            )
        },
        [3],
    )
    m = batch_metrics(data)
    assert m["train/episodes"] == 0 and "train/env_return" not in m


def test_running_norm_matches_the_pooled_moments_and_travels_with_the_policy():
    from safedrive.models.networks import RunningNorm, norms
    from safedrive.policies.reference import load_actor

    first, second = torch.randn(50, 70) * 3 + 1, torch.randn(30, 70) * 0.5 - 2
    norm = RunningNorm(70)
    norm.update(first)
    norm.update(second)
    pooled = torch.cat([first, second])
    torch.testing.assert_close(norm.mean, pooled.mean(0))
    torch.testing.assert_close(norm.var, pooled.var(0, unbiased=False))
    actor = make_actor(70, 5, {"hidden_sizes": [16], "activation": "relu", "obs_norm": True})
    [inside] = norms(actor)
    inside.update(pooled)
    state = {
        "policy": actor.state_dict(),
        "config": {"model": {"hidden_sizes": [16], "activation": "relu", "obs_norm": True}},
    }
    again = load_actor(state, 70, 5)
    td = TensorDict({"observation": pooled[:4]}, [4])
    torch.testing.assert_close(again(td.clone())["logits"], actor(td.clone())["logits"])

"""model.closing: each vehicle row's closing rate (an inverse time to collision) as an attention feature. By hand,
inside the encoder's invariances, in the normalisation's statistics, and in a tiny run that evaluates."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg, run_scalars
from tensordict import TensorDict
from test_attention import ATTENTION, logits, observations

import safedrive.training.trainer
from safedrive.config.checkpoint import load_checkpoint
from safedrive.models.networks import RunningNorm, closing_rate, make_actor, make_critic, norms, update_norms
from safedrive.policies.reference import load_policy

CLOSING = ATTENTION | {"closing": True}


def test_the_closing_rate_by_hand():
    rows = torch.zeros(2, 5, 7)
    rows[:, :, 0] = 1.0
    rows[0, 1, [1, 3]] = torch.tensor([45 / 200, -8 / 80])  # 45 m ahead (40 m gap), 8 m/s slower: 0.2 /s
    rows[0, 2, [1, 3]] = torch.tensor([45 / 200, 8 / 80])  # ahead and faster: they part, -0.2 /s
    rows[0, 3, [1, 3]] = torch.tensor([-15 / 200, 4 / 80])  # 15 m behind (10 m gap), 4 m/s faster: 0.4 /s
    rows[0, 4, [1, 3]] = torch.tensor([5.5 / 200, -30 / 80])  # a 0.5 m gap (read as 1 m), 30 m/s: clipped to 1
    rows[1, 0, [1, 3]] = torch.tensor([0.5, 25 / 80])  # the ego's own row is absolute: 0
    rows[1, 1, [1, 3]] = torch.tensor([105 / 200, 0.0])  # same speed: 0
    rates = closing_rate(rows)[..., 0]
    torch.testing.assert_close(rates[0], torch.tensor([0.0, 0.2, -0.2, 0.4, 1.0]))
    torch.testing.assert_close(rates[1, :2], torch.tensor([0.0, 0.0]))


@pytest.mark.parametrize("obs_norm", [False, True])
def test_absent_vehicles_still_do_not_change_the_output(obs_norm):
    actor = make_actor(70, 5, CLOSING | {"obs_norm": obs_norm})
    rows = observations()
    update_norms([actor], rows.reshape(-1, 70) * 3 + 1)
    filled = rows.clone()
    filled[:, 6:, 1:] = torch.randn(16, 4, 6) * 5
    torch.testing.assert_close(logits(actor.module[0], filled), logits(actor.module[0], rows), rtol=0, atol=1e-6)
    slower = rows.clone()
    slower[:, 3, 3] -= 0.3  # only a present vehicle's speed changes: its closing rate, and the output, move
    assert not torch.allclose(logits(actor.module[0], slower), logits(actor.module[0], rows), atol=1e-4)


def test_permuting_the_other_vehicles_still_does_not_change_the_output():
    critic = make_critic(70, CLOSING)
    rows = observations(present=10)
    order = torch.tensor([0, 4, 9, 1, 3, 8, 2, 7, 5, 6])
    value = critic(TensorDict({"observation": rows.flatten(1)}, [16]))["state_value"]
    shuffled = critic(TensorDict({"observation": rows[:, order].flatten(1)}, [16]))["state_value"]
    torch.testing.assert_close(shuffled, value, rtol=0, atol=1e-6)


def test_the_statistics_see_the_rows_with_their_closing_rate():
    """An attention norm is shown 8-wide rows (the 7 features and the rate); an MLP's, the flat observation."""
    attention = make_actor(70, 5, CLOSING | {"obs_norm": True})
    mlp = make_actor(70, 5, {"name": "mlp", "hidden_sizes": [16], "activation": "relu", "obs_norm": True})
    flat = observations(n=40, present=10).reshape(-1, 70)
    update_norms([attention, mlp], flat)
    [inside], [outside] = norms(attention), norms(mlp)
    rows = flat.reshape(-1, 10, 7)
    expected = torch.cat([rows, closing_rate(rows)], dim=-1).reshape(-1, 8)
    torch.testing.assert_close(inside.mean, expected.mean(0))
    torch.testing.assert_close(inside.var, expected.var(0, unbiased=False))
    torch.testing.assert_close(outside.mean, flat.mean(0))
    assert isinstance(inside, RunningNorm) and inside.mean.shape == (8,)


@pytest.mark.slow
def test_a_tiny_run_with_closing_rates_trains_and_evaluates(tmp_path):
    run = tmp_path / "run"
    overrides = ["model=attention", "model.closing=true", "model.obs_norm=true", "model.embed_sizes=[16]"]
    safedrive.training.trainer.train(compose_cfg(*TINY_ENVPOOL, *overrides, "logger=csv"), run)
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["config"]["model"]["closing"] is True
    assert state["policy"]["module.0.module.embed.0.weight"].shape[-1] == 8, list(state["policy"])
    assert sorted(run_scalars(run, "loss/objective")) == [64, 128]
    policy = load_policy(run / "checkpoint.pt")
    action = policy(TensorDict({"observation": observations(4).flatten(1)}, [4]))["action"]
    assert action.shape == (4,) and ((action >= 0) & (action < 5)).all()


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["model=attention", "model.closing=maybe"], "model.closing='maybe' is not allowed; model.closing must be"),
        (["model.closing=true"], "model.closing=True is not allowed; model.closing must be False with model.name=mlp"),
    ],
)
def test_bad_closing_values_are_one_line(overrides, message):
    assert_one_line_error(overrides, message)

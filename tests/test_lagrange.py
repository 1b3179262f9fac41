"""The Lagrange multiplier against hand-computed values; validation; exact resume from a state dict."""

from __future__ import annotations

import io
import math

import pytest
import torch

from safedrive.agents.multiplier import Lagrange

# ------------------------------------------------------------------------------------------- gradient


def run(lagrange: Lagrange, costs: list[float]) -> list[float]:
    return [lagrange.update(cost) for cost in costs]


def test_gradient_rises_above_the_limit_and_falls_below():
    lagrange = Lagrange(cost_limit=0.25, rule="gradient", lr=0.5, init=0.0, max=10.0)
    assert lagrange.value == 0.0
    # +0.5 * (0.75 - 0.25) = +0.25 per update, then -0.5 * 0.25 = -0.125 per update
    assert run(lagrange, [0.75, 0.75, 0.75]) == pytest.approx([0.25, 0.5, 0.75])
    assert run(lagrange, [0.0, 0.0]) == pytest.approx([0.625, 0.5])
    assert run(lagrange, [0.25]) == pytest.approx([0.5])  # at the limit: unchanged
    assert lagrange.value == pytest.approx(0.5)


def test_gradient_is_clamped_at_zero_and_at_max():
    lagrange = Lagrange(cost_limit=0.5, rule="gradient", lr=1.0, init=0.25, max=1.0)
    assert run(lagrange, [0.0, 0.0]) == [0.0, 0.0]  # 0.25 - 0.5 -> 0, and stays there
    assert run(lagrange, [1.0]) == pytest.approx([0.5])  # leaves 0 at once: no hidden debt
    assert run(lagrange, [1.5, 3.0, 3.0]) == [1.0, 1.0, 1.0]
    assert run(lagrange, [0.0]) == pytest.approx([0.5])  # leaves max at once


# ------------------------------------------------------------------------------------------------ pid


def pid(**kwargs) -> Lagrange:
    args = {"cost_limit": 0.1, "kp": 1.0, "ki": 0.5, "kd": 2.0, "ema_alpha": 0.5, "delay": 2, "init": 0.2, "max": 10.0}
    return Lagrange(rule="pid", **{**args, **kwargs})


def test_pid_matches_hand_computed_steps():
    lagrange = pid()
    assert lagrange.value == 0.2  # lambda starts at init (I starts at init)
    # step  J    delta  I                ema(J)               P     delayed    D              lambda
    # 1     0.5  0.4    0.2+0.2=0.4      0.5 (first sample)   0.4   0.5 (self) 0              0.4+0.4     = 0.8
    # 2     0.9  0.8    0.4+0.4=0.8      0.5+0.5*0.4=0.7      0.6   0.5 (oldest) 0.2          0.6+0.8+0.4 = 1.8
    # 3     0.1  0.0    0.8              0.7-0.5*0.6=0.4      0.3   0.5 (step 1) 0            0.3+0.8     = 1.1
    # 4     1.3  1.2    0.8+0.6=1.4      0.4+0.5*0.9=0.85     0.75  0.7 (step 2) 0.15         0.75+1.4+0.3 = 2.45
    assert run(lagrange, [0.5, 0.9, 0.1, 1.3]) == pytest.approx([0.8, 1.8, 1.1, 2.45])


def test_pid_derivative_looks_delay_updates_back():
    # same costs, delay 1: step 4 compares 0.85 with step 3's 0.4 -> D = 0.45, lambda = 0.75 + 1.4 + 0.9
    assert run(pid(delay=1), [0.5, 0.9, 0.1, 1.3])[-1] == pytest.approx(3.05)


def test_pid_integral_and_output_are_clamped():
    lagrange = pid(cost_limit=0.5, kp=1.0, ki=0.1, kd=0.0, ema_alpha=1.0, init=0.05, max=0.6)
    # J=0: I = max(0, 0.05 - 0.05) = 0; P = -0.5 -> lambda clipped at 0; then I stays at 0 (not -0.05)
    assert run(lagrange, [0.0, 0.0]) == [0.0, 0.0]
    assert lagrange.state_dict()["integral"] == 0.0
    # J=1: I = 0.05, P = 0.5 -> 0.55; J=2: I = 0.2, P = 1.5 -> 1.7 clipped at 0.6
    assert run(lagrange, [1.0, 2.0]) == pytest.approx([0.55, 0.6])


def test_pid_with_only_ki_is_integral_control():
    lagrange = pid(kp=0.0, kd=0.0, ki=1.0, init=0.0)
    assert run(lagrange, [0.3, 0.3, 0.0]) == pytest.approx([0.2, 0.4, 0.3])


# ------------------------------------------------------------------------------------------- state dict


@pytest.mark.parametrize("make", [pid, lambda: Lagrange(0.1, "gradient", lr=0.3, init=0.5)])
def test_state_dict_round_trip_continues_identically(make):
    costs = [0.5, 0.9, 0.1, 1.3, 0.0, 0.7, 0.2, 0.05]
    reference = make()
    expected = run(reference, costs)
    first = make()
    run(first, costs[:3])
    buffer = io.BytesIO()
    torch.save({"lagrange": first.state_dict()}, buffer)
    buffer.seek(0)
    state = torch.load(buffer, weights_only=True)["lagrange"]
    resumed = make()
    resumed.load_state_dict(state)
    assert resumed.value == first.value
    assert run(resumed, costs[3:]) == expected[3:]  # exactly, not approximately


def test_state_dict_holds_only_plain_values():
    lagrange = pid()
    run(lagrange, [0.5, 0.9])
    state = lagrange.state_dict()
    assert set(state) == {"rule", "value", "integral", "cost_ema", "history", "updates"}
    assert all(type(v) in (str, float, int, list) for v in state.values())
    assert all(type(v) is float for v in state["history"])


def test_loading_the_other_rules_state_is_refused():
    with pytest.raises(ValueError, match="rule"):
        Lagrange(0.1, "gradient").load_state_dict(pid().state_dict())


# ---------------------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"cost_limit": -0.1}, "cost_limit"),
        ({"cost_limit": math.inf}, "cost_limit"),
        ({"cost_limit": math.nan}, "cost_limit"),
        ({"rule": "adam"}, "rule"),
        ({"lr": 0.0}, "lr"),
        ({"lr": -1.0}, "lr"),
        ({"init": -0.5}, "init"),
        ({"init": 2.0, "max": 1.0}, "max"),
        ({"kp": -1.0}, "kp"),
        ({"ki": -1.0}, "ki"),
        ({"kd": -1.0}, "kd"),
        ({"ema_alpha": 0.0}, "ema_alpha"),
        ({"ema_alpha": 1.5}, "ema_alpha"),
        ({"delay": 0}, "delay"),
        ({"delay": 2.5}, "delay"),
        ({"delay": True}, "delay"),
        ({"max": "big"}, "max"),
    ],
)
def test_constructor_rejects_bad_parameters(kwargs, name):
    args = {"cost_limit": 0.1, **kwargs}
    with pytest.raises(ValueError, match=name) as error:
        Lagrange(**args)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("cost", [math.nan, math.inf])
def test_update_rejects_non_finite_costs(cost):
    lagrange = Lagrange(0.1)
    with pytest.raises(ValueError, match="episode_cost"):
        lagrange.update(cost)
    assert lagrange.value == 0.0


def test_the_pid_rule_with_every_key_set():
    lagrange = Lagrange(0.1, "pid", kp=1.0, ki=0.5, kd=2.0, lr=0.3, ema_alpha=0.5, delay=2, init=0.2, max=10.0)
    assert run(lagrange, [0.5, 0.9]) == pytest.approx([0.8, 1.8])

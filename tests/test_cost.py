"""SafetyCost: hand-computed costs, the transform contract (specs single/serial/parallel), partial resets."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import CONTRACT_ENVS, check_contract, contract_env
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv

from transforms import SafetyCost


class CountingEnv(EnvBase):
    """A tiny env whose safety flags follow its step counter ``t`` (per env of the batch).

    ``collision = t % 3 == 2``, ``deviation = t % 2 == 1``; episodes terminate at ``t == 5``.
    """

    def __init__(self, batch: int | None = None) -> None:
        super().__init__(batch_size=torch.Size([] if batch is None else [batch]))
        shape = (*self.batch_size, 1)
        flag = {"n": 2, "shape": shape, "dtype": torch.bool}
        self.observation_spec = Composite(
            observation=Unbounded(shape),
            collision=Categorical(**flag),
            deviation=Categorical(**flag),
            shape=self.batch_size,
        )
        self.action_spec = Categorical(2, shape=self.batch_size)
        self.reward_spec = Unbounded(shape)
        self.done_spec = Composite(done=Categorical(**flag), terminated=Categorical(**flag), shape=self.batch_size)
        self.t = torch.zeros(shape, dtype=torch.int64)

    def _entries(self) -> dict[str, torch.Tensor]:
        return {"observation": self.t.float(), "collision": self.t % 3 == 2, "deviation": self.t % 2 == 1}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        self.t = torch.where(reset.reshape(self.t.shape), 0, self.t) if reset is not None else self.t * 0
        done = torch.zeros_like(self.t, dtype=torch.bool)
        return TensorDict({**self._entries(), "done": done, "terminated": done.clone()}, self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.t = self.t + 1
        done = self.t >= 5
        entries = {**self._entries(), "reward": torch.ones(self.t.shape), "done": done, "terminated": done.clone()}
        return TensorDict(entries, self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        pass


def make_env(batch: int | None = None, weight: float = 0.5) -> TransformedEnv:
    return TransformedEnv(CountingEnv(batch), SafetyCost(deviation_weight=weight))


def flags(collision, deviation) -> TensorDict:
    col = torch.tensor(collision).unsqueeze(-1)
    return TensorDict({"collision": col, "deviation": torch.tensor(deviation).unsqueeze(-1)}, [len(collision)])


# ------------------------------------------------------------------------------------------- values


@pytest.mark.parametrize(
    "weight, expected",
    [(0.0, [1.0, 0.0, 1.0, 0.0]), (0.5, [1.5, 0.5, 1.0, 0.0]), (2.0, [3.0, 2.0, 1.0, 0.0])],
)
def test_cost_is_collision_plus_weighted_deviation(weight, expected):
    step = flags([True, False, True, False], [True, True, False, False])
    out = SafetyCost(deviation_weight=weight)._step(TensorDict({}, [4]), step)
    assert out["cost"].dtype == torch.float32
    assert out["cost"].shape == (4, 1)
    assert out["cost"].squeeze(-1).tolist() == pytest.approx(expected)


def test_default_weight_makes_cost_the_crash_indicator():
    out = SafetyCost()._step(TensorDict({}, [2]), flags([True, False], [True, True]))
    assert out["cost"].squeeze(-1).tolist() == [1.0, 0.0]


def test_custom_keys():
    transform = SafetyCost(1.0, collision_key="crashed", deviation_key="offroad", out_key=("safety", "c"))
    step = TensorDict({"crashed": torch.tensor([[True]]), "offroad": torch.tensor([[True]])}, [1])
    assert transform._step(TensorDict({}, [1]), step)["safety", "c"].item() == 2.0
    assert transform.in_keys == ["crashed", "offroad"]


def test_forward_fills_root_and_next_of_stored_data():
    data = flags([True, False], [False, True])
    data.set("next", flags([False, True], [True, True]))
    out = SafetyCost(0.25)(data)
    assert out["cost"].squeeze(-1).tolist() == [1.0, 0.25]
    assert out["next", "cost"].squeeze(-1).tolist() == [0.25, 1.25]


@pytest.mark.parametrize("weight", [-0.1, math.inf, math.nan])
def test_rejects_bad_weights(weight):
    with pytest.raises(ValueError, match="deviation_weight"):
        SafetyCost(deviation_weight=weight)


# ------------------------------------------------------------------------------------------- in an env


def test_rollout_costs_follow_the_flags():
    env = make_env(weight=0.5)
    rollout = env.rollout(5)
    # t = 1..5: collision at t=2,5; deviation at t=1,3,5
    assert rollout["next", "cost"].squeeze(-1).tolist() == pytest.approx([0.5, 1.0, 0.5, 0.0, 1.5])
    assert rollout["cost"][0].item() == 0.0
    assert "cost" not in env.full_reward_spec
    assert env.reward_key == "reward"


@pytest.mark.parametrize("kind", CONTRACT_ENVS)
def test_passes_check_env_specs(kind):
    check_contract(kind, make_env)


@pytest.mark.slow
def test_parallel_env_rollout():
    env = contract_env("parallel", make_env)
    try:
        rollout = env.rollout(3)
        assert rollout["next", "cost"].squeeze(-1).tolist() == [[0.5, 1.0, 0.5]] * 2
    finally:
        env.close()


def test_partial_reset_zeroes_only_the_reset_envs():
    env = make_env(batch=3, weight=0.5)
    td = env.reset()
    for _ in range(2):  # t = 2: collision, no deviation -> cost 1.0 everywhere
        td = env.step(env.rand_action(td))
        td = td["next"].clone()
    assert td["cost"].squeeze(-1).tolist() == [1.0, 1.0, 1.0]
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    assert after["cost"].squeeze(-1).tolist() == [1.0, 0.0, 1.0]
    assert after["observation"].squeeze(-1).tolist() == [2.0, 0.0, 2.0]
    nxt = env.step(env.rand_action(after))["next"]
    # t = 3, 1, 3: deviation only -> 0.5 each
    assert nxt["cost"].squeeze(-1).tolist() == pytest.approx([0.5, 0.5, 0.5])


def test_collector_style_auto_reset_keeps_costs_per_env():
    env = make_env(batch=2, weight=0.0)
    rollout = env.rollout(7, break_when_any_done=False)
    # episodes end at t=5 and restart: t = 1,2,3,4,5,1,2 -> collision at t=2 and t=5
    expected = [0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0]
    assert rollout["next", "cost"][0].squeeze(-1).tolist() == expected
    assert rollout["next", "cost"][1].squeeze(-1).tolist() == expected

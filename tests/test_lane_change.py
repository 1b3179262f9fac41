"""LaneChangeReward and env.charge_lane_changes: hand-computed rewards, the transform contract, partial resets, and the
real highway env on both backends (the env return stays highway-env's)."""

from __future__ import annotations

import math

import pytest
import torch
from conftest import CONTRACT_ENVS, check_contract, compose_cfg, contract_env
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv

from safedrive.common.errors import ConfigError
from safedrive.config.cli import check_command_line
from safedrive.envs.backends.envpool import EnvPoolBackend
from safedrive.envs.backends.gym import GymBackend
from safedrive.envs.factory import make_env as make_highway
from safedrive.envs.highway import lane_change_term
from transforms import LaneChangeReward

LEFT, IDLE, RIGHT, FASTER, SLOWER = range(5)


class ClockEnv(EnvBase):
    """Reward ``t`` (the step counter, per env of the batch) on each step; 5 actions; episodes end at ``t == 4``."""

    def __init__(self, batch: int | None = None) -> None:
        super().__init__(batch_size=torch.Size([] if batch is None else [batch]))
        shape = (*self.batch_size, 1)
        flag = {"n": 2, "shape": shape, "dtype": torch.bool}
        self.observation_spec = Composite(observation=Unbounded(shape), shape=self.batch_size)
        self.action_spec = Categorical(5, shape=self.batch_size)
        self.reward_spec = Unbounded(shape)
        self.done_spec = Composite(done=Categorical(**flag), terminated=Categorical(**flag), shape=self.batch_size)
        self.t = torch.zeros(shape)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        self.t = torch.where(reset.reshape(self.t.shape), 0.0, self.t) if reset is not None else self.t * 0
        done = torch.zeros(self.t.shape, dtype=torch.bool)
        return TensorDict({"observation": self.t.clone(), "done": done, "terminated": done.clone()}, self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.t = self.t + 1
        done = self.t >= 4
        entries = {"observation": self.t.clone(), "reward": self.t.clone(), "done": done, "terminated": done.clone()}
        return TensorDict(entries, self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        pass


def make_env(batch: int | None = None, reward: float = -0.25) -> TransformedEnv:
    return TransformedEnv(ClockEnv(batch), LaneChangeReward(reward))


def step_with(env: TransformedEnv, td: TensorDict, actions: list[int]) -> TensorDict:
    td.set("action", torch.tensor(actions))
    return env.step(td)["next"]


# ------------------------------------------------------------------------------------------- values


def test_only_lane_changes_are_charged():
    root = TensorDict({"action": torch.tensor([LEFT, IDLE, RIGHT, FASTER, SLOWER])}, [5])
    step = TensorDict({"reward": torch.tensor([[1.0], [0.5], [0.0], [-1.0], [0.2]])}, [5])
    out = LaneChangeReward(-0.1)._step(root, step)["reward"].squeeze(-1).tolist()
    assert out == pytest.approx([0.9, 0.5, -0.1, -1.0, 0.2])


def test_one_hot_actions_and_custom_lane_actions():
    one_hot = torch.nn.functional.one_hot(torch.tensor([LEFT, RIGHT, SLOWER]), 5)
    root, step = TensorDict({"action": one_hot}, [3]), TensorDict({"reward": torch.zeros(3, 1)}, [3])
    assert LaneChangeReward(-1.0)._step(root, step.clone())["reward"].squeeze(-1).tolist() == [-1.0, -1.0, 0.0]
    only_left = LaneChangeReward(2.0, lane_actions=(LEFT,))
    assert only_left._step(root, step.clone())["reward"].squeeze(-1).tolist() == [2.0, 0.0, 0.0]


def test_forward_rewrites_stored_rewards():
    data = TensorDict({"action": torch.tensor([RIGHT, IDLE]), "next": {"reward": torch.ones(2, 1)}}, [2])
    assert LaneChangeReward(-0.5)(data)["next", "reward"].squeeze(-1).tolist() == [0.5, 1.0]


@pytest.mark.parametrize("reward", [math.inf, -math.inf, math.nan, "a"])
def test_rejects_a_reward_that_is_not_a_finite_number(reward):
    with pytest.raises(ValueError, match="reward"):
        LaneChangeReward(reward)


def test_table1_lane_change_reward_on_the_normalised_scale():
    # Table 1: collision -3, right lane 0.2, high speed 0.8 -> the reward spans 4 before it is mapped onto [0, 1]
    assert lane_change_term(dict(compose_cfg().env.config)) == pytest.approx(-0.05 / 4)
    assert lane_change_term({}) == 0.0  # highway-env's defaults: no lane-change reward


# ------------------------------------------------------------------------------------------- in an env


def test_rollout_rewards_follow_the_actions():
    env, td = make_env(), None
    td = env.reset()
    rewards = []
    for action in (LEFT, IDLE, RIGHT, SLOWER):
        td = step_with(env, td, action)
        rewards.append(td["reward"].item())
    assert rewards == pytest.approx([1 - 0.25, 2.0, 3 - 0.25, 4.0])
    assert env.reward_spec == ClockEnv().reward_spec


@pytest.mark.parametrize("kind", CONTRACT_ENVS)
def test_passes_check_env_specs(kind):
    check_contract(kind, make_env)


@pytest.mark.slow
def test_parallel_env_rollout_charges_each_env_by_its_own_action():
    env = contract_env("parallel", make_env)
    try:
        td = step_with(env, env.reset(), [LEFT, FASTER])
        assert td["reward"].squeeze(-1).tolist() == [0.75, 1.0]
    finally:
        env.close()


def test_partial_reset_leaves_the_charge_to_each_step_action():
    env = make_env(batch=3, reward=-0.5)
    td = step_with(env, env.reset(), [IDLE, IDLE, IDLE])
    td = step_with(env, td, [IDLE, IDLE, IDLE])  # t = 2 everywhere
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    td = env.reset(td)
    assert td["observation"].squeeze(-1).tolist() == [2.0, 0.0, 2.0]
    td = step_with(env, td, [LEFT, RIGHT, SLOWER])  # t = 3, 1, 3
    assert td["reward"].squeeze(-1).tolist() == pytest.approx([2.5, 0.5, 3.0])


@pytest.mark.parametrize("backend", ["envpool", "gym"])
def test_the_highway_env_charges_lane_changes_and_keeps_its_own_env_reward(backend):
    env_cfg = compose_cfg("env.charge_lane_changes=true").env
    if backend == "envpool":  # a batch of 2
        env, steps = make_highway(env_cfg, EnvPoolBackend.evaluation(2), seed=5), ([LEFT, IDLE], [SLOWER, RIGHT])
    else:  # stock highway-env: one env, a scalar action
        env, steps = make_highway(env_cfg, GymBackend.evaluation(1), seed=5), (LEFT, SLOWER, RIGHT)
    try:
        td = env.reset()
        for actions in steps:
            td.set("action", torch.tensor(actions))
            out = env.step(td)["next"]
            charged = torch.isin(torch.tensor(actions), torch.tensor([LEFT, RIGHT])).reshape(out["reward"].shape)
            expected = out["env_reward"].to(out["reward"].dtype) - 0.0125 * charged
            assert torch.allclose(out["reward"], expected, atol=1e-6)
            td = out.exclude("reward", "done", "terminated", "truncated")
    finally:
        env.close()


def test_off_by_default_and_a_bad_value_is_one_line():
    assert compose_cfg().env.charge_lane_changes is False
    env = make_highway(compose_cfg().env, EnvPoolBackend.evaluation(1), seed=0)
    td = env.reset()
    td.set("action", torch.tensor([LEFT]))
    out = env.step(td)["next"]
    assert torch.equal(out["reward"], out["env_reward"].to(out["reward"].dtype))
    with pytest.raises(ConfigError) as info:
        check_command_line(["env.charge_lane_changes=maybe"])
    assert "\n" not in str(info.value) and "env.charge_lane_changes" in str(info.value)

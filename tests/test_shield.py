"""ActionShield: hand-computed actions and penalties, the transform contract, partial resets; the TTC shield's
decisions on hand-built observations; the shield on real highway-env and EnvPool envs; its config errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch
from conftest import CONTRACT_ENVS, FAST, TINY_ENVPOOL, check_contract, compose_cfg, contract_env, env_of, plain
from tensordict import TensorDict, TensorDictBase
from test_rule import SLOW_AHEAD, A, observation
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

import safedrive.training.trainer
from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.cli import check_command_line
from safedrive.envs.highway import META_ACTIONS
from safedrive.evaluate import deployed_transforms
from safedrive.evaluate import main as evaluate
from safedrive.policies.rule import TTCShield
from safedrive.training.metrics import batch_metrics
from transforms import ActionShield
from transforms.args import ArgumentError


def no_two_after_two(observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """A toy shield: action 2 is unsafe once the env's counter (the observation) reaches 2; 0 replaces it."""
    unsafe = (action == 2) & (observation.reshape(action.shape) >= 2)
    return torch.where(unsafe, torch.zeros_like(action), action)


class EchoEnv(EnvBase):
    """A tiny env with 3 actions: it observes its step counter ``t`` and the action it executed last.

    Episodes terminate at ``t == 4``; the reward is 1 at every step.
    """

    def __init__(self, batch: int | None = None) -> None:
        super().__init__(batch_size=torch.Size([] if batch is None else [batch]))
        shape = (*self.batch_size, 1)
        flag = {"n": 2, "shape": shape, "dtype": torch.bool}
        self.observation_spec = Composite(
            observation=Unbounded(shape), executed=Unbounded(shape, dtype=torch.int64), shape=self.batch_size
        )
        self.action_spec = Categorical(3, shape=self.batch_size)
        self.reward_spec = Unbounded(shape)
        self.done_spec = Composite(done=Categorical(**flag), terminated=Categorical(**flag), shape=self.batch_size)
        self.t = torch.zeros(shape, dtype=torch.int64)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        self.t = torch.where(reset.reshape(self.t.shape), 0, self.t) if reset is not None else self.t * 0
        done = torch.zeros_like(self.t, dtype=torch.bool)
        entries = {"observation": self.t.float(), "executed": torch.full_like(self.t, -1)}
        return TensorDict({**entries, "done": done, "terminated": done.clone()}, self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        executed = tensordict["action"].reshape(self.t.shape)
        self.t = self.t + 1
        done = self.t >= 4
        entries = {"observation": self.t.float(), "executed": executed, "reward": torch.ones(self.t.shape)}
        return TensorDict({**entries, "done": done, "terminated": done.clone()}, self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        pass


def make_env(batch: int | None = None, penalty: float = 0.25) -> TransformedEnv:
    return TransformedEnv(EchoEnv(batch), ActionShield(no_two_after_two, penalty=penalty))


def always_two(td: TensorDictBase) -> TensorDictBase:
    return td.set("action", torch.full(td.batch_size, 2, dtype=torch.int64))


# ------------------------------------------------------------------------------------------- values


def test_inverse_replaces_unsafe_actions_and_flags_them():
    data = TensorDict({"observation": torch.tensor([[0.0], [2.0], [3.0], [5.0]]), "action": torch.tensor([2, 2, 1, 2])})
    data.batch_size = [4]
    executed = ActionShield(no_two_after_two).inv(data)
    assert executed["action"].tolist() == [2, 0, 1, 0]
    assert executed["shielded"].squeeze(-1).tolist() == [False, True, False, True]
    assert data["action"].tolist() == [2, 2, 1, 2] and data.get("shielded", None) is None


@pytest.mark.parametrize(
    "penalty, expected", [(0.0, [0.5, 0.5, -1.0]), (0.25, [0.5, 0.25, -1.0]), (2.0, [0.5, -1.5, -1.0])]
)
def test_the_penalty_is_subtracted_where_the_shield_acted(penalty, expected):
    executed = TensorDict({"shielded": torch.tensor([[False], [True], [False]])}, [3])
    step = TensorDict({"reward": torch.tensor([[0.5], [0.5], [-1.0]])}, [3])
    out = ActionShield(no_two_after_two, penalty=penalty)._step(executed, step)
    assert out["reward"].squeeze(-1).tolist() == pytest.approx(expected)
    assert out["shielded"].squeeze(-1).tolist() == [False, True, False]


@pytest.mark.parametrize("penalty", [-0.1, math.inf, math.nan, "high"])
def test_rejects_bad_penalties(penalty):
    with pytest.raises(ArgumentError, match="penalty"):
        ActionShield(no_two_after_two, penalty=penalty)


def test_rejects_a_shield_that_is_not_callable():
    with pytest.raises(TypeError, match="shield must be callable"):
        ActionShield(shield=3)


# ------------------------------------------------------------------------------------------- in an env


def test_the_env_executes_the_shielded_action_and_the_rollout_keeps_the_agents():
    rollout = make_env(penalty=0.25).rollout(4, always_two)
    # t before each step = 0, 1, 2, 3: action 2 is unsafe from t = 2 on
    assert rollout["action"].tolist() == [2, 2, 2, 2]
    assert rollout["next", "executed"].squeeze(-1).tolist() == [2, 2, 0, 0]
    assert rollout["next", "shielded"].squeeze(-1).tolist() == [False, False, True, True]
    assert rollout["next", "reward"].squeeze(-1).tolist() == pytest.approx([1.0, 1.0, 0.75, 0.75])
    assert rollout["shielded"][0].item() is False  # a reset flags nothing


@pytest.mark.parametrize("kind", CONTRACT_ENVS)
def test_passes_check_env_specs(kind):
    check_contract(kind, make_env)


@pytest.mark.slow
def test_parallel_env_rollout():
    env = contract_env("parallel", make_env)
    try:
        rollout = env.rollout(4, always_two)
        assert rollout["next", "shielded"].squeeze(-1).tolist() == [[False, False, True, True]] * 2
    finally:
        env.close()


def test_partial_reset_clears_only_the_reset_envs():
    env = make_env(batch=3)
    td = env.reset()
    for _ in range(3):  # t = 3 after the third step: its action 2 (at t = 2) was shielded everywhere
        td = env.step(always_two(td))["next"].clone()
    assert td["shielded"].squeeze(-1).tolist() == [True, True, True]
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    assert after["shielded"].squeeze(-1).tolist() == [True, False, True]
    nxt = env.step(always_two(after))["next"]
    # t = 3, 0, 3 before this step: only the reset env may take action 2
    assert nxt["executed"].squeeze(-1).tolist() == [0, 2, 0]
    assert nxt["shielded"].squeeze(-1).tolist() == [True, False, True]


# ------------------------------------------------------------------------------------------- the TTC shield


@pytest.mark.parametrize(
    "others, lane, proposed, executed",
    [
        ((), 1, "FASTER", "FASTER"),  # empty road: anything goes
        ((), 1, "LANE_LEFT", "LANE_LEFT"),
        ((SLOW_AHEAD,), 1, "FASTER", "LANE_LEFT"),  # staying behind a 2 s TTC: the rule's overtake instead
        ((SLOW_AHEAD,), 1, "IDLE", "LANE_LEFT"),
        ((SLOW_AHEAD,), 1, "LANE_RIGHT", "LANE_RIGHT"),  # the right lane is clear too: kept
        ((SLOW_AHEAD, (2.0, -4.0, 0.0)), 1, "LANE_LEFT", "LANE_RIGHT"),  # into a car alongside: replaced
        (((2.0, 4.0, 0.0),), 1, "LANE_RIGHT", "IDLE"),  # no danger ahead, right lane blocked: the rule's IDLE
        (((2.0, 4.0, 0.0),), 1, "SLOWER", "SLOWER"),
        ((), 0, "LANE_LEFT", "LANE_LEFT"),  # no lane to the left, no danger: it keeps the lane, safe
        ((SLOW_AHEAD,), 0, "LANE_LEFT", "LANE_RIGHT"),  # ... with danger it is staying in the lane: replaced
        ((SLOW_AHEAD, (2.0, -4.0, 0.0), (-6.0, 4.0, 0.0)), 1, "FASTER", "SLOWER"),  # boxed in: brake
        ((SLOW_AHEAD, (2.0, -4.0, 0.0), (-6.0, 4.0, 0.0)), 1, "SLOWER", "SLOWER"),
    ],
)
def test_ttc_shield_decisions(others, lane, proposed, executed):
    shield = TTCShield(lanes_count=3)
    out = shield(observation(*others, lane=lane), torch.tensor(A[proposed]))
    assert out.item() == A[executed] and out.dtype == torch.int64 and out.shape == ()


def test_ttc_shield_keeps_the_batch_shape_and_dtype():
    obs = torch.stack([observation(SLOW_AHEAD), observation()]).expand(3, 2, 70)
    out = TTCShield(lanes_count=3)(obs, torch.full((3, 2), A["IDLE"], dtype=torch.int32))
    assert out.shape == (3, 2) and out.dtype == torch.int32
    assert out[:, 0].tolist() == [A["LANE_LEFT"]] * 3 and out[:, 1].tolist() == [A["IDLE"]] * 3


@pytest.mark.parametrize("overrides", [["variant=shield", *FAST], ["variant=shield", "backend.num_envs=4"]])
def test_the_shield_variant_on_real_envs(overrides):
    """Stock highway-env (fast variant, single env) and EnvPool (4 envs): specs hold, FASTER gets shielded."""
    cfg = compose_cfg(*overrides)
    env = env_of(cfg, seed=3)
    try:
        check_env_specs(env, seed=3)
        faster = A["FASTER"]
        rollout = env.rollout(
            30, lambda td: td.set("action", torch.full(td.batch_size, faster)), break_when_any_done=False
        )
        assert (rollout["action"] == faster).all()  # the agent's own action is what the rollout keeps
        assert rollout["next", "shielded"].any()
    finally:
        env.close()


@pytest.mark.parametrize(
    "override, message",
    [
        ("variant.transforms.shield.penalty=-1", "variant.transforms.shield.penalty=-1 is not allowed; "),
        ("variant.transforms.shield.shield.ttc=-2", "variant.transforms.shield.shield.ttc=-2 is not allowed; "),
        ("variant.transforms.shield.shield.lanes_count=0", "variant.transforms.shield.shield.lanes_count=0 is not"),
        ("+variant.transforms.shield.shield.gap=1", "variant.transforms.shield.shield.gap is not a known key; allowed"),
        ("variant.transforms.shield.shield._target_=nope.X", "variant.transforms.shield.shield._target_='nope.X'"),
    ],
)
def test_bad_shield_values_are_one_line(override, message, capsys):
    with pytest.raises(ConfigError) as info:
        check_command_line(["variant=shield", override])
    assert str(info.value).startswith(message) and "\n" not in str(info.value)
    assert capsys.readouterr().err == ""  # nothing else printed (Hydra's get_object logs several lines)


# ------------------------------------------------------------------------------------------- evaluation


def test_only_the_shield_acts_in_deployment():
    shielded = deployed_transforms(plain(compose_cfg("variant=lagrangian_shield").variant), bare=False)
    assert [type(t) for t in shielded] == [ActionShield]
    assert deployed_transforms(plain(compose_cfg("variant=lagrangian_shield").variant), bare=True) == []
    assert deployed_transforms(plain(compose_cfg("variant=soft").variant), bare=False) == []


def always(run: Path, action: int) -> None:
    """Rewrites ``run``'s checkpoint so that its policy's most likely action is ``action`` on every observation."""
    state = load_checkpoint(run / "checkpoint.pt")
    last = [name for name in state["policy"] if name.endswith(".weight")][-1]
    state["policy"][last].zero_()
    bias = state["policy"][last.removesuffix("weight") + "bias"]
    bias.zero_()
    bias[action] = 10.0
    torch.save(state, run / "checkpoint.pt")


def test_evaluation_keeps_the_shield_which_cuts_crashes_and_bare_takes_it_off(tmp_path):
    """A shield run's policy made constant FASTER (it crashes in every episode alone), evaluated on the same 12
    EnvPool episodes with its shield and ``--bare``: each is the reference constant FASTER with the shield and
    without it, episode for episode, and the shield cuts the crashes per km by more than half."""
    run = tmp_path / "run"
    tiny = [word for word in TINY_ENVPOOL if not word.startswith("env.config.duration")]  # the rule's env: default
    safedrive.training.trainer.train(compose_cfg(*tiny, "variant=shield", "logger=csv"), run)
    rows = (run / "csv" / "scalars" / "train" / "shielded.csv").read_text().split()
    assert [int(row.split(",")[0]) for row in rows] == [64, 128]  # one share per batch
    assert all(0.0 <= float(row.split(",")[1]) <= 1.0 for row in rows)
    always(run, META_ACTIONS["faster"])
    episodes = ["--episodes", "12", "--num-envs", "4"]
    shielded = evaluate([str(run), *episodes])[0]
    bare = evaluate([str(run), *episodes, "--bare"])[0]
    reference = evaluate([str(tmp_path / "faster"), *episodes, "--rule", "--constant", "faster"])[0]
    behind = evaluate([str(tmp_path / "shielded"), *episodes, "--rule", "--constant", "faster", "--shield"])[0]
    assert bare["crashes"] == 12 and bare["shielded_share"] is None and bare["metrics"] == reference["metrics"]
    assert shielded["metrics"] == behind["metrics"] and shielded["shielded_share"] == behind["shielded_share"] > 0.2
    per_km = {
        name: result["metrics"]["collisions_per_100km"]["mean"]
        for name, result in (("shield", shielded), ("bare", bare))
    }
    assert per_km["shield"] < 0.5 * per_km["bare"]
    assert shielded["metrics"]["env_return"]["low"] > bare["metrics"]["env_return"]["high"]
    saved = json.loads((run / "eval.json").read_text())
    assert saved["bare"] is False and saved["shielded_share"] == shielded["shielded_share"]
    assert json.loads((run / "eval_bare.json").read_text())["bare"] is True


def test_the_shield_share_of_a_batch_is_logged():
    flags = torch.tensor([[[True], [False]], [[False], [True]]])  # 2 envs x 2 steps, half of them shielded
    zeros = torch.zeros(2, 2, 1)
    step = {"shielded": flags, "done": zeros.bool(), "reward": zeros, "env_reward": zeros, "speed": zeros}
    data = TensorDict({"next": TensorDict(step, [2, 2])}, [2, 2])
    assert batch_metrics(data)["train/shielded"] == 0.5
    del data["next", "shielded"]
    assert "train/shielded" not in batch_metrics(data)

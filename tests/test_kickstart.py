"""Teacher-guided PPO: the KL weight's schedule by hand, a warm start that copies its teacher, plain PPO at weight
0, the teacher term's metrics in the CSV, the collection switched on both backends, and a resume that keeps the
schedule."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
from conftest import FAST, TINY_ENVPOOL, TINY_PPO, assert_one_line_error, compose_cfg, env_of, run_scalars
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from test_teacher import BEHIND_LEFT, BEHIND_RIGHT, FAR_SLOW, IMMINENT, LANES, observation

import safedrive.training.trainer
from safedrive.agents.kickstart import KickstartAgent
from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.policies.reference import load_policy
from safedrive.policies.teacher import Teacher

# 256 frames in batches of 64: two warm-start batches, then PPO with the weight 1.0, then 0.6 (halfway from 1 to the
# floor 0.2)
KICKSTART = [
    *TINY_ENVPOOL,
    "variant=kickstart",
    "ppo.total_frames=256",
    "variant.agent.warmup_frames=128",
    "variant.agent.kl_decay_frames=128",
    "variant.agent.kl_coeff=1.0",
    "variant.agent.kl_floor=0.2",
    "logger=csv",
]


@pytest.fixture(scope="module")
def kickstart_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("kickstart") / "run"
    safedrive.training.trainer.train(compose_cfg(*KICKSTART), run)
    return run


def test_the_kl_weight_schedule_by_hand():
    agent = KickstartAgent(Teacher(3), warmup_frames=1000, kl_coeff=2.0, kl_decay_frames=4000)
    weights = [agent.kl_weight(frames) for frames in (0, 999, 1000, 2000, 3000, 4999, 5000, 9000)]
    assert weights == pytest.approx([0.0, 0.0, 2.0, 1.5, 1.0, 2.0 * 1 / 4000, 0.0, 0.0])
    assert KickstartAgent(Teacher(3), 1000, 2.0, 0).kl_weight(1000) == 0.0  # no decay frames: no term
    held = KickstartAgent(Teacher(3), 1000, 2.0, None)  # null decay frames: held at kl_coeff after the warm start
    assert [held.kl_weight(frames) for frames in (999, 1000, 10**9)] == [0.0, 2.0, 2.0]
    # held at 2 for 3000 frames after the warm start (to 4000), then 2 -> 0 over the 4000 after that
    hold = KickstartAgent(Teacher(3), 1000, 2.0, 4000, kl_hold_frames=3000)
    weights = [hold.kl_weight(frames) for frames in (999, 1000, 3999, 4000, 5000, 7000, 8000, 10**9)]
    assert weights == pytest.approx([0.0, 2.0, 2.0, 2.0, 1.5, 0.5, 0.0, 0.0])
    assert KickstartAgent(Teacher(3), 1000, 2.0, None, kl_hold_frames=3000).kl_weight(10**9) == 2.0
    # 2 -> the floor 0.4 over 4000 frames: 0.4 + 1.6 x the share left
    floor = KickstartAgent(Teacher(3), 1000, 2.0, 4000, kl_floor=0.4)
    assert [floor.kl_weight(frames) for frames in (999, 1000, 3000, 5000, 10**9)] == pytest.approx(
        [0.0, 2.0, 1.2, 0.4, 0.4]
    )


class FixedLogits(torch.nn.Module):
    """An actor stand-in whose logits are its observations."""

    def __init__(self) -> None:
        super().__init__()
        self.module = [TensorDictModule(lambda obs: obs, in_keys=["observation"], out_keys=["logits"])]


def test_the_teacher_term_by_hand():
    """Four states whose logits are given: the term is the mean cross-entropy toward the teacher's actions."""
    agent = KickstartAgent(Teacher(3), 0, 1.0, 100)
    agent.actor = FixedLogits()
    logits = torch.tensor(
        [[0.0, 0, 0, 0, 2], [1.0, 0, 0, 0, 1], [0.0, 0, 3, 0, 1], [0.0, 1, 0, 0, 0]]
    )  # LANE_LEFT, IDLE, LANE_RIGHT, FASTER, SLOWER
    taught = torch.tensor([4, 0, 4, 1])
    batch = TensorDict({"observation": logits, "teacher_action": taught}, batch_size=[4])
    each = [torch.logsumexp(row, 0) - row[action] for row, action in zip(logits, taught, strict=True)]
    torch.testing.assert_close(agent.teacher_loss(batch), sum(each) / 4)


def test_the_swerves_are_counted_by_hand():
    """Three states of a swerving teacher (last_ttc 1 s): its swerve to LANE_LEFT, the shield's own LANE_LEFT on
    a clear lane, and SLOWER behind a far car that the policy also proposes: one swerve, not made by the policy."""
    teacher = Teacher(LANES, constant="slower", shield=True, change_ttc=20.0, last_ttc=1.0)
    states = torch.stack(
        [
            observation(IMMINENT, BEHIND_LEFT, BEHIND_RIGHT),
            observation(IMMINENT),
            observation(FAR_SLOW, BEHIND_LEFT, BEHIND_RIGHT),
        ]
    )
    logits = torch.tensor([[0.0, 1, 0, 0, 2], [1.0, 0, 0, 0, 0], [0.0, 0, 1, 0, 3]])
    taught = teacher(states)
    assert taught.tolist() == [0, 0, 4]
    agent = KickstartAgent(teacher, 0, 1.0, 100)
    assert agent.swerves(states, logits, taught) == {"kickstart/swerves": 1.0, "kickstart/swerves_agreed": 0.0}
    assert agent.swerves(states, logits + torch.tensor([3.0, 0, 0, 0, 0]), taught)["kickstart/swerves_agreed"] == 1.0
    assert KickstartAgent(Teacher(LANES), 0, 1.0, 100).swerves(states, logits, taught) == {}


def test_a_schedule_with_no_teacher_term_is_refused():
    """0 decay frames gives no term at all: with a hold or a floor that asks for one, it is refused in one line."""
    for override in ("variant.agent.kl_hold_frames=200000", "variant.agent.kl_floor=0.5"):
        assert_one_line_error(
            ["variant=kickstart", "variant.agent.kl_decay_frames=0", override],
            "variant.agent: kl_decay_frames=0 gives no teacher term, yet kl_hold_frames=",
        )
    with pytest.raises(ConfigError, match="kl_hold_frames=200000 and kl_floor=5 ask for one"):
        KickstartAgent(Teacher(3), 0, 50.0, 0, kl_hold_frames=200000, kl_floor=5.0)
    assert KickstartAgent(Teacher(3), 0, 1.0, 0).kl_weight(10) == 0.0  # plainly no term: allowed


def test_a_tiny_run_logs_the_schedule_and_the_teacher_term(kickstart_run):
    assert run_scalars(kickstart_run, "kickstart/warm") == {64: 1.0, 128: 1.0, 192: 0.0, 256: 0.0}
    assert run_scalars(kickstart_run, "kickstart/kl_weight") == pytest.approx({64: 0.0, 128: 0.0, 192: 1.0, 256: 0.6})
    share = run_scalars(kickstart_run, "kickstart/teacher_share")
    assert share[64] == share[128] == 1.0  # the teacher drove the warm start
    assert set(run_scalars(kickstart_run, "loss/teacher")) == {64, 128, 192, 256}
    assert set(run_scalars(kickstart_run, "loss/objective")) == {192, 256}  # ClipPPOLoss after the warm start only
    state = load_checkpoint(kickstart_run / "checkpoint.pt")
    assert state["kickstart"] == {"frames": 256} and not any("teacher" in key for key in state["policy"])


def test_a_warm_start_copies_its_teacher(tmp_path):
    """Eight warm-start batches on the default teacher (constant SLOWER behind the shield), then the deployed policy
    alone on fresh states that the teacher drives to: it agrees with the teacher, where the untrained one did not.

    The teacher brakes on most states and changes lanes on a few; how well a policy learns those few is measured in
    docs/safety/driver.md, not here."""
    run = tmp_path / "run"
    cfg = compose_cfg(*KICKSTART, "ppo.total_frames=512", "variant.agent.warmup_frames=512")
    safedrive.training.trainer.train(cfg, run)
    agreement = run_scalars(run, "kickstart/agreement")  # each measured before the update on that batch's states
    assert agreement[64] < 0.5 and agreement[512] >= 0.9, agreement
    teacher = Teacher(3, constant="slower", shield=True)
    env = env_of(cfg, seed=999)
    states = env.rollout(50, TensorDictModule(teacher, ["observation"], ["action"]), break_when_any_done=False)
    observation = states["observation"].reshape(-1, 70)
    actions = load_policy(run / "checkpoint.pt")(TensorDict({"observation": observation}, [len(observation)]))
    env.close()
    assert (actions["action"] == teacher(observation)).float().mean() >= 0.9


def test_weight_zero_is_plain_ppo(tmp_path):
    """No warm start and kl_coeff 0: the same losses and returns as PPO-Baseline, row for row."""
    tiny = [*TINY_ENVPOOL, "ppo.total_frames=192", "logger=csv", "seed=3"]
    safedrive.training.trainer.train(compose_cfg(*tiny), tmp_path / "ppo")
    zero = ["variant=kickstart", "variant.agent.warmup_frames=0", "variant.agent.kl_coeff=0"]
    safedrive.training.trainer.train(compose_cfg(*tiny, *zero), tmp_path / "kick")
    for name in ("loss/objective", "loss/critic", "train/reward", "train/env_reward"):
        assert run_scalars(tmp_path / "kick", name) == run_scalars(tmp_path / "ppo", name), name
    assert not (tmp_path / "kick" / "csv" / "scalars" / "loss" / "teacher.csv").exists()


def test_resume_restores_the_schedule(kickstart_run, tmp_path):
    """The run above cut back to its checkpoint at 128 frames (the end of the warm start), then resumed."""
    run = shutil.copytree(kickstart_run, tmp_path / "run")
    state = load_checkpoint(run / "checkpoint.pt")
    state |= {"frames": 128, "complete": False, "history": [row for row in state["history"] if row[0] <= 128]}
    state["kickstart"]["frames"] = 128
    torch.save(state, run / "checkpoint.pt")
    safedrive.training.trainer.train(OmegaConf.load(run / "config.yaml"), run)
    assert run_scalars(run, "kickstart/kl_weight") == pytest.approx({64: 0.0, 128: 0.0, 192: 1.0, 256: 0.6})
    assert run_scalars(run, "kickstart/warm") == {64: 1.0, 128: 1.0, 192: 0.0, 256: 0.0}


@pytest.mark.slow
def test_the_gym_backends_workers_hand_over_from_the_teacher(tmp_path):
    """Under the gym backend the collector's workers run copies of the policy: the warm flag reaches them."""
    run = tmp_path / "run"
    overrides = [*FAST, *TINY_PPO, "ppo.total_frames=192", "variant=kickstart", "variant.agent.warmup_frames=64"]
    safedrive.training.trainer.train(
        compose_cfg(*overrides, "variant.agent.teacher.constant=faster", "logger=csv"), run
    )
    share = run_scalars(run, "kickstart/teacher_share")
    assert share[64] == 1.0 and share[128] < 1.0 and share[192] < 1.0, share


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "variant.agent.warmup_frames=-1",
            "variant.agent.warmup_frames=-1 is not allowed; variant.agent.warmup_frames",
        ),
        ("variant.agent.kl_coeff=-0.5", "variant.agent.kl_coeff=-0.5 is not allowed"),
        ("variant.agent.kl_decay_frames=1.5", "variant.agent.kl_decay_frames=1.5 is not allowed"),
        ("variant.agent.kl_hold_frames=-3", "variant.agent.kl_hold_frames=-3 is not allowed"),
        (
            "variant.agent.kl_floor=2",
            "variant.agent.kl_floor=2 is not allowed; variant.agent.kl_floor must be in [0, kl",
        ),
        ("variant.agent.teacher.constant=brake", "variant.agent.teacher.constant='brake' is not allowed; "),
        ("variant.agent.teacher.ttc=-1", "variant.agent.teacher.ttc=-1 is not allowed"),
        ("+variant.agent.balance=true", "variant.agent.balance is not a known key; allowed: teacher, warmup_frames"),
        ("+variant.agent.beta=1", "variant.agent.beta is not a known key; allowed: teacher, warmup_frames"),
    ],
)
def test_bad_kickstart_values_are_one_line(override, message):
    assert_one_line_error(["variant=kickstart", override], message)

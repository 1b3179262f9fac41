"""Bad input stops before any env is built, with one line naming the key and what is allowed."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import compose_cfg

import safedrive.train
from safedrive.config import ConfigError, check_group_choices, validate

BAD_VALUES = [
    (["variant=soft", "variant.reward_blend.alpha=1.0"], "variant.reward_blend.alpha", "[0, 1)"),
    (["variant=soft", "variant.reward_blend.alpha=-0.1"], "variant.reward_blend.alpha", "[0, 1)"),
    (["variant=soft", "variant.reward_blend.collision_penalty=-3"], "variant.reward_blend.collision_penalty", ">= 0"),
    (["variant=soft", "variant.reward_blend.deviation_penalty=-1"], "variant.reward_blend.deviation_penalty", ">= 0"),
    (["variant=soft", "variant.reward_blend.count=episode"], "variant.reward_blend.count", "step"),
    (["variant=hard", "variant.safety_terminate.max_collisions=0"], "variant.safety_terminate.max_collisions", ">= 1"),
    (["variant=hard", "variant.safety_terminate.max_deviations=0"], "variant.safety_terminate.max_deviations", "null"),
    (["variant=hard", "variant.safety_terminate.collision_penalty=-10"], "safety_terminate.collision_penalty", ">= 0"),
    (["variant=hard", "variant.safety_terminate.deviation_penalty=-1"], "safety_terminate.deviation_penalty", ">= 0"),
    (["variant=hard", "variant.safety_terminate.safe_bonus=-3"], "variant.safety_terminate.safe_bonus", ">= 0"),
    (["ppo.minibatch_size=100"], "ppo.frames_per_batch", "multiple of ppo.minibatch_size=100"),
    (["backend=gym", "backend.num_workers=3"], "ppo.frames_per_batch", "multiple of backend.num_workers=3"),
    (["ppo.total_frames=0"], "ppo.total_frames", "positive integer"),
    (["ppo.gamma=0"], "ppo.gamma", "(0, 1]"),
    (["ppo.gae_lambda=1.5"], "ppo.gae_lambda", "(0, 1]"),
    (["ppo.lr=-1e-4"], "ppo.lr", "> 0"),
    (["env.deviation=offroad"], "env.deviation", "road"),
    (["backend=gym", "backend.num_workers=0"], "backend.num_workers", ">= 1"),
    (["backend=envpool", "backend.num_envs=3"], "ppo.frames_per_batch", "multiple of backend.num_envs=3"),
    (["backend=envpool", "backend.num_threads=0"], "backend.num_threads", ">= 1"),
    (["backend=envpool", "env.id=merge-v0"], "env.id", "highway-v0, highway-fast-v0"),
    (["backend=envpool", "+env.config.manual_control=true"], "env.config.manual_control", "supported: "),
    (["backend=envpool", "env.config.observation.type=OccupancyGrid"], "env.config.observation.type", "Kinematics"),
    (["backend=envpool", "env.config.action.type=ContinuousAction"], "env.config.action", "DiscreteMetaAction"),
    (["device=tpu"], "device", "cuda"),
    (["torch_threads=0"], "torch_threads", ">= 1"),
]


@pytest.mark.parametrize("overrides, key, allowed", BAD_VALUES, ids=[" ".join(o) for o, _, _ in BAD_VALUES])
def test_each_rule_rejects_its_bad_value(overrides, key, allowed):
    with pytest.raises(ConfigError) as info:
        validate(compose_cfg(*overrides))
    message = str(info.value)
    assert "\n" not in message and key in message and allowed in message


@pytest.mark.parametrize("backend", ["gym", "envpool"])
@pytest.mark.parametrize("variant", ["baseline", "soft", "hard"])
def test_the_shipped_configs_are_valid(variant, backend):
    validate(compose_cfg(f"variant={variant}", f"backend={backend}"))


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["variant=sfot"], "variant='sfot' is not a known variant; allowed: baseline, hard, soft"),
        (["-m", "variant=soft,hadr"], "variant='hadr' is not a known variant"),
        (["logger=tensorboard"], "logger='tensorboard' is not a known logger"),
        (["backend=cuda"], "backend='cuda' is not a known backend; allowed: envpool, gym"),
    ],
)
def test_unknown_group_choices_are_rejected(overrides, message):
    with pytest.raises(ConfigError, match=message):
        check_group_choices(overrides)


def test_known_group_choices_pass():
    check_group_choices(["-m", "variant=baseline,soft,hard", "seed=1,2,3", "env=highway", "ppo.lr=1e-3"])


def test_train_rejects_before_building_any_env(monkeypatch, tmp_path):
    def no_env(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(safedrive.train, "make_env", no_env)
    with pytest.raises(ConfigError, match="alpha"):
        safedrive.train.train(compose_cfg("variant=soft", "variant.reward_blend.alpha=2"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["variant=sfot"], "error: variant='sfot' is not a known variant; allowed: baseline, hard, soft"),
        (["variant=hard", "variant.safety_terminate.collision_penalty=-1"], "error: variant.safety_terminate."),
    ],
)
def test_cli_prints_one_line_and_exits_2(args, message, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "safedrive.train", *args], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message)

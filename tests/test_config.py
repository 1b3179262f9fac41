"""Bad input stops before any env is built, with one line naming the key and what is allowed."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from conftest import VARIANT_ROADS, compose_cfg, variant_road
from omegaconf import OmegaConf

import safedrive.training.trainer
from safedrive.common.errors import ConfigError
from safedrive.config.cli import check_command_line
from safedrive.config.schema import check_config
from safedrive.config.variants import registry
from safedrive.envs.backend import registry as backend_registry

RB, ST = "variant.transforms.reward_blend", "variant.transforms.safety_terminate"
BAD_VALUES = [
    (["variant=soft", f"{RB}.alpha=1.0"], f"{RB}.alpha", "[0, 1)"),
    (["variant=soft", f"{RB}.alpha=-0.1"], f"{RB}.alpha", "[0, 1)"),
    (["variant=soft", f"{RB}.collision_penalty=-3"], f"{RB}.collision_penalty", ">= 0"),
    (["variant=soft", f"{RB}.deviation_penalty=-1"], f"{RB}.deviation_penalty", ">= 0"),
    (["variant=soft", f"{RB}.count=episode"], f"{RB}.count", "step"),
    (["variant=hard", f"{ST}.max_collisions=0"], f"{ST}.max_collisions", ">= 1"),
    (["variant=hard", f"{ST}.max_deviations=0"], f"{ST}.max_deviations", "null"),
    (["variant=hard", f"{ST}.collision_penalty=-10"], "safety_terminate.collision_penalty", ">= 0"),
    (["variant=hard", f"{ST}.deviation_penalty=-1"], "safety_terminate.deviation_penalty", ">= 0"),
    (["variant=hard", f"{ST}.safe_bonus=-3"], f"{ST}.safe_bonus", ">= 0"),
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
        check_config(compose_cfg(*overrides))
    message = str(info.value)
    assert "\n" not in message and key in message and allowed in message


@pytest.mark.parametrize("backend", list(backend_registry()))
@pytest.mark.parametrize("variant", list(registry()))
def test_the_shipped_configs_are_valid(variant, backend):
    road = variant_road(variant, backend)
    if road is None:  # a road this backend lacks: refused in one line
        with pytest.raises(ConfigError, match=f"is not available with backend={backend}"):
            check_config(compose_cfg(f"variant={variant}", f"backend={backend}", VARIANT_ROADS[variant][0]))
        return
    check_config(compose_cfg(f"variant={variant}", f"backend={backend}", *road))


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            ["variant=sfot"],
            f"variant='sfot' is not a known variant; allowed: {', '.join(sorted(registry()))}",
        ),
        (["-m", "variant=soft,hadr"], "variant='hadr' is not a known variant"),
        (["logger=tensorboard"], "logger='tensorboard' is not a known logger"),
        (["backend=cuda"], "backend='cuda' is not a known backend; allowed: envpool, gym"),
    ],
)
def test_unknown_group_choices_are_rejected(overrides, message):
    with pytest.raises(ConfigError, match=message):
        check_command_line(overrides)


def test_known_group_choices_pass():
    assert check_command_line(["-m", "variant=baseline,soft,hard", "seed=1,2,3", "env=highway", "ppo.lr=1e-3"]) == 9


def test_train_rejects_before_building_any_env(monkeypatch, tmp_path):
    def no_env(*args, **kwargs):
        raise AssertionError("an env was built")

    monkeypatch.setattr(safedrive.training.trainer, "make_env", no_env)
    with pytest.raises(ConfigError, match="alpha"):
        safedrive.training.trainer.train(compose_cfg("variant=soft", f"{RB}.alpha=2"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["variant=sfot"],
            "error: variant='sfot' is not a known variant; allowed: baseline, gap_shield, hard, kickstart, "
            "kickstart_gap, kickstart_hard, kickstart_lagrangian, kickstart_soft, lagrangian, lagrangian_shield, "
            "shield, shield_distill, soft",
        ),
        (["variant=hard", f"{ST}.collision_penalty=-1"], f"error: {ST}.collision_penalty=-1"),
    ],
)
def test_cli_prints_one_line_and_exits_2(args, message, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "safedrive.train", *args], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(message)


SCHEMA_RULES = [
    (["+foo=1"], "foo is not a known key; allowed: env, backend"),
    (["ppo.lrr=1"], "ppo.lrr is not a known key; allowed: total_frames"),
    (["+ppo.lrr=1"], "ppo.lrr is not a known key; allowed: total_frames"),
    (["+env.deviaton=road"], "env.deviaton is not a known key; allowed: id, deviation"),
    (["model.width=3"], "model.width is not a known key; allowed: name, hidden_sizes, activation"),
    (["logger.tensorboard=true"], "logger.tensorboard is not a known key; allowed: csv, wandb, project"),
    (["+checkpoint.keep=3"], "checkpoint.keep is not a known key; allowed: every_frames, keep_frames"),
    (["variant=soft", f"+{RB}.beta=1"], f"{RB}.beta is not a known key; allowed: alpha"),
    (["variant=hard", f"+{ST}.c_max=1"], f"{ST}.c_max is not a known key"),
    (["backend=gym", "backend.num_envs=4"], "backend.num_envs is not a known key; allowed: name, num_workers"),
    (["+backend.num_workers=2"], "backend.num_workers is not a known key; allowed: name, num_envs, num_threads"),
    (["env.config.lanes=3"], "env.config.lanes is not a known key"),
    (["backend=gym", "+env.config.lanes=3"], "env.config.lanes=3 is not allowed; env.config.lanes must be a key of"),
    (["backend=gym", "env.id=highway-v9"], "env.id='highway-v9' is not allowed; env.id must be a highway-env scenario"),
    (["ppo.lr=fast"], "ppo.lr='fast' is not allowed; ppo.lr must be of type float"),
    (["ppo.total_frames=1.5"], "ppo.total_frames='1.5' is not allowed; ppo.total_frames must be of type integer"),
    (["seed=x"], "seed='x' is not allowed; seed must be of type integer"),
    (["seed_blocks=maybe"], "seed_blocks='maybe' is not allowed; seed_blocks must be of type bool"),
    (["seed_blocks=false", "seed=2147483000"], "seed=2147483000 is not allowed; seed must be in [0, 2147447743]"),
    (["logger.wandb=maybe"], "logger.wandb='maybe' is not allowed; logger.wandb must be of type bool"),
    (["model.hidden_sizes=[a]"], "model.hidden_sizes[0]='a' is not allowed"),
    (["checkpoint.every_frames=0"], "checkpoint.every_frames=0 is not allowed; checkpoint.every_frames must be a posi"),
    (["ppo.total_frames=-5"], "ppo.total_frames=-5 is not allowed"),
    (
        ["ppo.total_frames=2000", "checkpoint.keep_frames=[1024,3072]"],  # whole batches of 1024: 2048 frames
        "checkpoint.keep_frames[1]=3072 is not allowed; checkpoint.keep_frames[1] must be in [1, 2048] (the run's",
    ),
    (["checkpoint.keep_frames=[0]"], "checkpoint.keep_frames[0]=0 is not allowed; checkpoint.keep_frames[0] must be"),
    (["checkpoint.keep_frames=[x]"], "checkpoint.keep_frames[0]='x' is not allowed"),
    (["variant=soft,hard"], "variant=soft,hard gives several values: add -m"),
    (["-m", "variant=soft,hard", "ppo.gamma=0.9,0"], "ppo.gamma=0.0 is not allowed; ppo.gamma must be in (0, 1]"),
    (["-m", "seed=1,x"], "seed='x' is not allowed"),
    (["resume=/nonexistent/run"], "resume='/nonexistent/run': no checkpoint.pt in /nonexistent/run"),
    (["-m", "resume=/some/run"], "resume='/some/run' continues one run"),
    (["-m", "hydra/launcher=jobllib"], "hydra/launcher='jobllib' is not known; allowed: basic, joblib, slurm"),
    (["-m", "hydra/launcher=joblib", "hydra.launcher.n_jobz=2"], "hydra.launcher.n_jobz is not a known key"),
]


@pytest.mark.parametrize("argv, message", SCHEMA_RULES, ids=[" ".join(a) for a, _ in SCHEMA_RULES])
def test_each_schema_rule_rejects_its_bad_value_before_any_job(argv, message):
    with pytest.raises(ConfigError) as info:
        check_command_line(argv)
    text = str(info.value)
    assert "\n" not in text and text.startswith(message), text


def test_a_whole_sweep_is_checked_and_counted():
    assert check_command_line(["-m", "variant=baseline,soft,hard", "seed=1,2,3,4,5", "hydra/launcher=joblib"]) == 15
    assert check_command_line(["--cfg", "job", "+nonsense=1"]) == 0  # Hydra's own flags are left to Hydra


def test_resume_refuses_overrides_that_change_results_and_a_foreign_config(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"")
    (tmp_path / "config.yaml").write_text("seed: 1\n")
    with pytest.raises(ConfigError, match=r"its config.yaml: env is missing"):
        check_command_line([f"resume={tmp_path}"])
    OmegaConf.save(compose_cfg(), tmp_path / "config.yaml", resolve=True)
    allowed = (
        r"\(allowed with resume: progress, device, torch_threads, ppo.compile, final_eval, tune, "
        r"checkpoint.keep_frames, and Hydra's"
    )
    with pytest.raises(ConfigError, match=rf"drop ppo.lr=1 {allowed}"):
        check_command_line([f"resume={tmp_path}", "ppo.lr=1"])
    assert check_command_line([f"resume={tmp_path}", "progress=false"]) == 1
    assert check_command_line([f"resume={tmp_path}", f"hydra.run.dir={tmp_path / 'record'}"]) == 1  # Hydra's own


@pytest.mark.slow
def test_compile_needs_a_cxx_compiler_and_says_so(monkeypatch):
    if not any(shutil.which(name) for name in ("g++", "c++", "clang++")):
        pytest.skip("no C++ compiler on PATH (g++, c++, clang++): ppo.compile=true cannot be allowed here")
    assert check_command_line(["ppo.compile=true"])
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(ConfigError) as info:
        check_command_line(["ppo.compile=true"])
    assert str(info.value) == (
        "ppo.compile=True is not allowed; ppo.compile must be false without a C++ compiler (g++, c++, clang++ on PATH)"
    )
    assert check_command_line(["ppo.compile=false"])

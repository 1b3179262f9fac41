"""Config checks that run before any env is built, each failing with one line that names the key."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from safedrive.envpool_backend import envpool_kwargs
from safedrive.envs import BACKENDS, DEVIATION_MODES
from safedrive.errors import ConfigError
from transforms.reward_blend import COUNT_MODES

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
GROUPS = ("env", "backend", "variant", "ppo", "model", "logger")
DEVICES = re.compile(r"^(auto|cpu|cuda(:\d+)?|mps)$")


def group_options(group: str, conf_dir: Path = CONF_DIR) -> list[str]:
    return sorted(path.stem for path in (conf_dir / group).glob("*.yaml"))


def check_group_choices(overrides: Sequence[str], conf_dir: Path = CONF_DIR) -> None:
    """Rejects an unknown config-group choice (``variant=sfot``) on the command line, sweeps included."""
    for override in overrides:
        match = re.fullmatch(r"[+~]?(\w+)=(.*)", override)
        if not match or match.group(1) not in GROUPS:
            continue
        group, value = match.groups()
        allowed = group_options(group, conf_dir)
        for choice in re.sub(r"^\w+\((.*)\)$", r"\1", value).split(","):
            choice = choice.strip()
            if choice and choice not in allowed:
                raise ConfigError(f"{group}={choice!r} is not a known {group}; allowed: {', '.join(allowed)}")


def _require(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is not allowed; {key} must be {allowed}")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def validate(cfg: DictConfig) -> None:
    """Checks the composed config; raises :class:`ConfigError` on the first bad value."""
    _require(bool(DEVICES.match(str(cfg.device))), "device", cfg.device, "auto, cpu, cuda or cuda:N")
    _require(isinstance(cfg.seed, int) and not isinstance(cfg.seed, bool), "seed", cfg.seed, "an integer")

    _require(isinstance(cfg.torch_threads, int) and cfg.torch_threads >= 1, "torch_threads", cfg.torch_threads, ">= 1")

    env = cfg.env
    _require(env.deviation in DEVIATION_MODES, "env.deviation", env.deviation, f"one of {list(DEVIATION_MODES)}")
    _require(
        _number(env.max_lateral_offset) and env.max_lateral_offset > 0,
        "env.max_lateral_offset",
        env.max_lateral_offset,
        "> 0 (metres)",
    )

    backend = cfg.backend
    _require(backend.name in BACKENDS, "backend.name", backend.name, f"one of {list(BACKENDS)}")
    batch_keys = ("num_workers",) if backend.name == "gym" else ("num_envs", "num_threads")
    for key in batch_keys:
        _require(isinstance(backend[key], int) and backend[key] >= 1, f"backend.{key}", backend[key], ">= 1")
    if backend.name == "envpool":
        envpool_kwargs(env.id, env.config)

    ppo = cfg.ppo
    for key in ("total_frames", "frames_per_batch", "minibatch_size", "num_epochs"):
        _require(isinstance(ppo[key], int) and ppo[key] >= 1, f"ppo.{key}", ppo[key], "a positive integer")
    _require(
        ppo.frames_per_batch % ppo.minibatch_size == 0,
        "ppo.frames_per_batch",
        ppo.frames_per_batch,
        f"a multiple of ppo.minibatch_size={ppo.minibatch_size}",
    )
    envs_key = batch_keys[0]
    _require(
        ppo.frames_per_batch % backend[envs_key] == 0,
        "ppo.frames_per_batch",
        ppo.frames_per_batch,
        f"a multiple of backend.{envs_key}={backend[envs_key]}",
    )
    for key in ("gamma", "gae_lambda"):
        _require(_number(ppo[key]) and 0 < ppo[key] <= 1, f"ppo.{key}", ppo[key], "in (0, 1]")
    for key in ("lr", "clip_epsilon", "max_grad_norm"):
        _require(_number(ppo[key]) and ppo[key] > 0, f"ppo.{key}", ppo[key], "> 0")
    for key in ("entropy_coeff", "critic_coeff"):
        _require(_number(ppo[key]) and ppo[key] >= 0, f"ppo.{key}", ppo[key], ">= 0")
    _require(
        ppo.loss_critic_type in ("l1", "l2", "smooth_l1"),
        "ppo.loss_critic_type",
        ppo.loss_critic_type,
        "one of ['l1', 'l2', 'smooth_l1']",
    )

    blend = cfg.variant.get("reward_blend")
    if blend:
        key = "variant.reward_blend"
        _require(_number(blend.alpha) and 0 <= blend.alpha < 1, f"{key}.alpha", blend.alpha, "in [0, 1)")
        for name in ("collision_penalty", "deviation_penalty"):
            _require(_number(blend[name]) and blend[name] >= 0, f"{key}.{name}", blend[name], ">= 0")
        _require(blend.count in COUNT_MODES, f"{key}.count", blend.count, f"one of {list(COUNT_MODES)}")

    hard = cfg.variant.get("safety_terminate")
    if hard:
        key = "variant.safety_terminate"
        _require(
            isinstance(hard.max_collisions, int) and hard.max_collisions >= 1,
            f"{key}.max_collisions",
            hard.max_collisions,
            "an integer >= 1",
        )
        _require(
            hard.max_deviations is None or (isinstance(hard.max_deviations, int) and hard.max_deviations >= 1),
            f"{key}.max_deviations",
            hard.max_deviations,
            "an integer >= 1, or null to disable",
        )
        for name in ("collision_penalty", "deviation_penalty", "safe_bonus"):
            _require(_number(hard[name]) and hard[name] >= 0, f"{key}.{name}", hard[name], ">= 0")

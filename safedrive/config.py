"""Config checks that run before any env is built, each failing with one line that names the key.

Hydra and the schema (:mod:`safedrive.schema`) reject unknown keys and wrong types; :func:`validate`
checks ranges and the combinations; :func:`check_command_line` runs both on every job of a sweep
before the first job starts, and turns Hydra's and OmegaConf's multi-line errors into one line.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

from safedrive import schema
from safedrive.envpool_backend import envpool_kwargs
from safedrive.envs import BACKENDS, DEVIATION_MODES
from safedrive.errors import ConfigError
from safedrive.keys import check_keys, one_line
from transforms.reward_blend import COUNT_MODES

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
GROUPS = ("env", "backend", "variant", "ppo", "model", "logger")
DEVICES = re.compile(r"^(auto|cpu|cuda(:\d+)?|mps)$")

schema.register()
OmegaConf.register_new_resolver("safedrive.run_dir", lambda resume, default: resume or default, replace=True)
OmegaConf.register_new_resolver(
    "safedrive.output_subdir", lambda resume: ".hydra_resume" if resume else ".hydra", replace=True
)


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


FLAGS_WITH_VALUE = {"-cp", "--config-path", "-cn", "--config-name", "-cd", "--config-dir", "-p", "--package"}
INFO_FLAGS = {"-h", "--help", "--hydra-help", "-i", "--info", "-c", "--cfg", "-sc", "--shell-completion", "--version"}


def command_line_overrides(argv: Sequence[str], hydra: bool = False) -> list[str]:
    """The config overrides of a command line (flags and their values dropped): Hydra's own settings
    (``hydra/launcher=...``, ``hydra.launcher.n_jobs=...``) if ``hydra``, else the others."""
    overrides, skip = [], False
    for arg in argv:
        if skip or arg in FLAGS_WITH_VALUE:
            skip = not skip
            continue
        if not arg.startswith("-") and bool(re.match(r"[+~]*hydra[./]", arg)) == hydra:
            overrides.append(arg)
    return overrides


def sweep_jobs(overrides: Sequence[str]) -> list[list[str]]:
    """Each job's overrides, as Hydra's basic sweeper expands ``a=1,2 b=x,y``."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return BasicSweeper.split_arguments(OverridesParser.create().parse_overrides(list(overrides)), None)[0]


def check_command_line(argv: Sequence[str], conf_dir: Path = CONF_DIR) -> int:
    """Composes and validates the config of every job the command line would run; returns the job count.

    Raises :class:`ConfigError` (one line) on the first bad job, before any job starts.
    """
    if any(arg.split("=")[0] in INFO_FLAGS for arg in argv):
        return 0
    from hydra import compose, initialize_config_dir

    from safedrive.checkpoint import check_resume

    multirun = "-m" in argv or "--multirun" in argv
    overrides = command_line_overrides(argv)
    check_group_choices(overrides, conf_dir)
    try:
        jobs = sweep_jobs(overrides) if multirun else [overrides]
    except Exception as error:
        raise ConfigError(one_line(error)) from None
    with initialize_config_dir(str(conf_dir), version_base="1.3"):
        settings = command_line_overrides(argv, hydra=True)
        configs = [_compose(compose, job, settings) for job in jobs]
    for cfg in configs:
        if cfg.resume is not None and multirun:
            raise ConfigError(
                f"resume={cfg.resume!r} continues one run; to continue a sweep, launch it again with the same "
                "hydra.sweep.dir and each job resumes from its own checkpoint"
            )
        if cfg.resume is None:
            validate(cfg)
        else:
            check_resume(Path(cfg.resume), [o for o in overrides if not o.startswith("resume=")])
    return len(configs)


def _compose(compose: Any, overrides: list[str], settings: list[str]) -> DictConfig:
    """The job's config; Hydra's own ``settings`` (the launcher and its keys) are checked with it, then dropped."""
    try:
        cfg = compose("config", overrides=[*overrides, *settings], return_hydra_config=True)
        with open_dict(cfg):
            cfg.pop("hydra")
        return cfg
    except Exception as error:
        message = one_line(error)
    if not any(override.split("=")[0].lstrip("+~") in message for override in overrides):
        # The error names no key: find the first override that fails.
        for i in range(len(overrides)):
            try:
                compose("config", overrides=overrides[: i + 1])
            except Exception:
                message = f"{overrides[i]}: {message}"
                break
    raise ConfigError(message)


def _require(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key}={value!r} is not allowed; {key} must be {allowed}")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def validate(cfg: DictConfig) -> None:
    """Checks the composed config; raises :class:`ConfigError` on the first bad value."""
    check_keys(cfg)
    _require(bool(DEVICES.match(str(cfg.device))), "device", cfg.device, "auto, cpu, cuda or cuda:N")
    _require(isinstance(cfg.seed, int) and not isinstance(cfg.seed, bool), "seed", cfg.seed, "an integer")

    _require(isinstance(cfg.torch_threads, int) and cfg.torch_threads >= 1, "torch_threads", cfg.torch_threads, ">= 1")

    env = cfg.env
    check_scenario(env.id, env.config, cfg.backend.name)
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
    every = cfg.checkpoint.every_frames
    _require(isinstance(every, int) and every >= 1, "checkpoint.every_frames", every, "a positive integer")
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


def _highway_scenarios() -> list[str]:
    import gymnasium
    import highway_env  # noqa: F401  (registers the scenarios)

    return sorted(k for k, spec in gymnasium.registry.items() if str(spec.entry_point).startswith("highway_env"))


@cache
def _scenario_keys(env_id: str) -> frozenset[str]:
    import gymnasium

    module, name = str(gymnasium.spec(env_id).entry_point).split(":")
    return frozenset(getattr(importlib.import_module(module), name).default_config())


def check_scenario(env_id: str, env_config: Any, backend: str) -> None:
    """A highway-env scenario that exists, and ``env.config`` keys that it reads (it ignores unknown ones)."""
    if backend != "gym":
        return  # envpool_kwargs checks its own scenarios and keys
    scenarios = _highway_scenarios()
    _require(env_id in scenarios, "env.id", env_id, f"a highway-env scenario: {', '.join(scenarios)}")
    known = _scenario_keys(env_id)
    for key in env_config:
        _require(
            key in known,
            f"env.config.{key}",
            env_config[key],
            f"a key of {env_id}'s config: {', '.join(sorted(known))}",
        )

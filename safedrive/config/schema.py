"""The config schema: one dataclass per config group, registered in Hydra's ConfigStore, each checking its ranges.

The schema fixes the keys and their types; values live in ``conf/`` only (every field here is ``MISSING``
or a structural default). Hydra rejects an unknown key or a value of the wrong type while composing;
:func:`check_config` turns the composed config into these dataclasses with ``OmegaConf.to_object``,
which runs each ``__post_init__``: the group's range table, then (in :class:`Config`) the rules that
join groups. That is the one place where values are checked, before any env is built.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import typing
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from hydra.errors import MissingConfigException
from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, MissingMandatoryValue, ValidationError

from safedrive.common.errors import ConfigError
from safedrive.common.metric_names import EVAL_METRICS
from safedrive.common.rules import check_table, require
from safedrive.config import variants
from safedrive.config.roads import check_final_backend, check_road
from safedrive.envs.backend import Backend, registry
from safedrive.envs.highway import DEVIATION_MODES
from safedrive.envs.ranges import check_highway_config
from transforms.args import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, POSITIVE_INT, UNIT_OPEN_LOW, Number, OneOf, Optional

DEVICES = re.compile(r"^(auto|cpu|cuda(:\d+)?|mps)$")
ACTIVATIONS = ("relu", "tanh", "elu")  # safedrive.models.networks builds these
ENCODERS = ("mlp", "attention")  # model.name: safedrive.models.networks.network
WIDTH = Number(1, 65_536, integer=True)
DIRECTIONS = ("maximize", "minimize")
SEED_LIMIT = 2**31 - 1  # EnvPool seeds are int32; training seeds its envs with (seed + frames) * envs + env index


@dataclass
class EnvConfig:
    id: str = MISSING
    deviation: str = MISSING
    max_lateral_offset: float = MISSING
    # Charge Table 1's lane_change_reward on each lane-change action (highway-env's highway reward omits it).
    charge_lane_changes: bool = False
    config: dict[str, Any] = field(default_factory=dict)  # highway-env's own config, checked by the backend

    def __post_init__(self) -> None:
        check_table(
            self,
            "env",
            {
                "deviation": OneOf(DEVIATION_MODES),
                "max_lateral_offset": Number(0, 100, low_open=True, text="> 0 (metres)"),
            },
        )
        check_highway_config(self.config)


@dataclass
class VariantConfig:
    """A variant: its display (``title``, ``colour``, ``order``), its env transforms and its agent.

    ``transforms`` maps a name to a ``_target_`` node, built in this order after the env's own entries;
    ``agent`` is a ``_target_`` node (default: plain PPO). See :mod:`safedrive.config.variants`.
    """

    name: str = MISSING
    title: str = MISSING
    colour: str = MISSING
    order: int = MISSING
    transforms: dict[str, Any] = field(default_factory=dict)
    agent: dict[str, Any] = field(default_factory=lambda: {"_target_": variants.DEFAULT_AGENT})

    def __post_init__(self) -> None:
        variants.check_variant(self.transforms, self.agent)


SCHEDULES = ("constant", "linear", "cosine")  # ppo.lr_schedule (safedrive.agents.schedule.LearningRate)
PPO_RANGES = {
    **dict.fromkeys(("total_frames", "frames_per_batch", "minibatch_size", "num_epochs"), POSITIVE_INT),
    **dict.fromkeys(("gamma", "gae_lambda"), UNIT_OPEN_LOW),
    **dict.fromkeys(("lr", "clip_epsilon", "max_grad_norm"), POSITIVE),
    **dict.fromkeys(("entropy_coeff", "critic_coeff"), NON_NEGATIVE),
    "loss_critic_type": OneOf(("l1", "l2", "smooth_l1")),
    "lr_schedule": OneOf(SCHEDULES),
    "lr_final": NON_NEGATIVE,
    "lr_frames": Optional(POSITIVE_INT),
}


# torch.compile on CPU builds its kernels with one of these (torch._inductor looks for them on PATH).
CXX_COMPILERS = ("g++", "c++", "clang++")


@dataclass
class PPOConfig:
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    minibatch_size: int = MISSING
    num_epochs: int = MISSING
    lr: float = MISSING
    lr_schedule: str = MISSING
    lr_final: float = MISSING
    lr_frames: int | None = None
    gamma: float = MISSING
    gae_lambda: float = MISSING
    clip_epsilon: float = MISSING
    entropy_coeff: float = MISSING
    critic_coeff: float = MISSING
    loss_critic_type: str = MISSING
    normalize_advantage: bool = MISSING
    max_grad_norm: float = MISSING
    recompute_advantage: bool = MISSING
    compile: bool = MISSING

    @property
    def planned_frames(self) -> int:
        """The frames a run collects: ``total_frames`` rounded up to whole batches."""
        return -(-self.total_frames // self.frames_per_batch) * self.frames_per_batch

    def __post_init__(self) -> None:
        check_table(self, "ppo", PPO_RANGES)
        require(
            self.frames_per_batch % self.minibatch_size == 0,
            "ppo.frames_per_batch",
            self.frames_per_batch,
            f"a multiple of ppo.minibatch_size={self.minibatch_size}",
        )
        if self.lr_schedule != "constant":
            require(self.lr_final <= self.lr, "ppo.lr_final", self.lr_final, f"at most ppo.lr={self.lr}")
        if self.compile:  # PATH is searched only when asked for
            found = any(shutil.which(name) for name in CXX_COMPILERS)
            require(found, "ppo.compile", True, f"false without a C++ compiler ({', '.join(CXX_COMPILERS)} on PATH)")


@dataclass
class ModelConfig:
    name: str = MISSING
    hidden_sizes: list[int] = MISSING
    activation: str = MISSING
    obs_norm: bool = MISSING
    # model=attention only (an MLP leaves them empty and 0): the per-vehicle embedding, heads and layers
    embed_sizes: list[int] = field(default_factory=list)
    heads: int = 0
    depth: int = 0
    closing: bool = False  # each vehicle row's closing rate (an inverse time to collision) as a feature

    def __post_init__(self) -> None:
        check_table(self, "model", {"name": OneOf(ENCODERS), "activation": OneOf(ACTIVATIONS)})
        widths(self.hidden_sizes, "model.hidden_sizes")
        if self.name == "mlp":
            for key, unused in (("embed_sizes", []), ("heads", 0), ("depth", 0), ("closing", False)):
                value = getattr(self, key)
                require(value == unused, f"model.{key}", value, f"{unused} with model.name=mlp (an attention key)")
            return
        widths(self.embed_sizes, "model.embed_sizes")
        check_table(self, "model", {"heads": POSITIVE_INT, "depth": POSITIVE_INT})
        width = self.embed_sizes[-1]
        require(width % self.heads == 0, "model.heads", self.heads, f"a divisor of model.embed_sizes[-1]={width}")


def widths(sizes: list[int], key: str) -> None:
    """``sizes`` is one or more layer widths."""
    require(len(sizes) >= 1, key, sizes, "one or more layer widths")
    for i, width in enumerate(sizes):
        require(WIDTH.allows(width), f"{key}[{i}]", width, WIDTH.describe())


@dataclass
class LoggerConfig:
    csv: bool = MISSING
    wandb: bool = MISSING
    project: str = MISSING


@dataclass
class CheckpointConfig:
    every_frames: int = MISSING
    keep_frames: list[int] = field(default_factory=list)  # snapshots (safedrive.training.snapshots)

    def __post_init__(self) -> None:
        check_table(self, "checkpoint", {"every_frames": POSITIVE_INT})


@dataclass
class FinalEvalConfig:
    """An evaluation of the final policy when training ends (``episodes`` 0: none), into ``eval_final.json``."""

    episodes: int = MISSING
    seed: int = MISSING
    num_envs: int = MISSING
    backend: str = MISSING

    def __post_init__(self) -> None:
        check_table(
            self,
            "final_eval",
            {
                "episodes": Number(0, integer=True, text="an integer >= 0 (0: no evaluation)"),
                "seed": Number(0, SEED_LIMIT - self.num_envs, integer=True),
                "num_envs": AT_LEAST_ONE,
                "backend": OneOf(list(registry())),
            },
        )


@dataclass
class TuneConfig:
    """What a run returns to a tuning study: the final evaluation's ``objectives``, each with its direction."""

    objectives: list[str] = MISSING
    directions: list[str] = MISSING

    def __post_init__(self) -> None:
        check_objectives(self.objectives, self.directions, "tune")


def check_objectives(objectives: list[str], directions: list[str], prefix: str) -> None:
    """Metrics of the final evaluation, each with ``maximize`` or ``minimize`` (``tune`` or ``study`` keys)."""
    require(len(objectives) >= 1, f"{prefix}.objectives", objectives, "one or more evaluation metrics")
    for i, name in enumerate(objectives):
        allowed = f"a metric that the final evaluation writes: one of {list(EVAL_METRICS)}"
        require(name in EVAL_METRICS, f"{prefix}.objectives[{i}]", name, allowed)
    for i, direction in enumerate(directions):
        require(direction in DIRECTIONS, f"{prefix}.directions[{i}]", direction, f"one of {list(DIRECTIONS)}")
    count = len(objectives)
    require(len(directions) == count, f"{prefix}.directions", directions, f"{count} directions, one each")


@dataclass
class Config:
    env: EnvConfig = MISSING
    backend: Any = MISSING  # a backend's dataclass (safedrive.envs.backend), set by its conf/backend file
    variant: VariantConfig = MISSING
    ppo: PPOConfig = MISSING
    model: ModelConfig = MISSING
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = MISSING
    final_eval: FinalEvalConfig = MISSING
    tune: TuneConfig = MISSING
    seed: int = MISSING
    seed_blocks: bool = MISSING
    device: str = MISSING
    torch_threads: int = MISSING
    progress: bool = MISSING
    resume: str | None = None

    def __post_init__(self) -> None:
        """The rules that join groups; each group has checked its own ranges already."""
        require(bool(DEVICES.match(str(self.device))), "device", self.device, "auto, cpu, cuda or cuda:N")
        check_device(self.device)
        check_table(self, "", {"torch_threads": AT_LEAST_ONE})
        backend: Backend = self.backend
        backends = tuple(registry().values())
        require(isinstance(backend, backends), "backend.name", backend, f"one of {list(registry())}")
        backend.check_env(self.env.id, self.env.config)
        if self.final_eval.episodes:
            check_final_backend(self.final_eval.backend, self.env.id, self.env.config)
        key, envs = backend.batch
        if self.seed_blocks:  # the collector's seeds (training.trainer.collector_seed)
            top, rule = (SEED_LIMIT + 1) // envs - 1 - self.ppo.planned_frames, "(seed + frames) * envs + env index"
        else:
            top, rule = SEED_LIMIT - self.ppo.planned_frames - envs, "seed + frames + env index"
        require(0 <= self.seed <= top, "seed", self.seed, f"in [0, {top}] ({rule} fits in int32)")
        planned = self.ppo.planned_frames
        for i, keep in enumerate(self.checkpoint.keep_frames):
            require(1 <= keep <= planned, f"checkpoint.keep_frames[{i}]", keep, f"in [1, {planned}] (the run's frames)")
        require(
            self.ppo.frames_per_batch % envs == 0,
            "ppo.frames_per_batch",
            self.ppo.frames_per_batch,
            f"a multiple of backend.{key}={envs}",
        )


def check_device(device: str) -> None:
    """A CUDA or MPS device must be there (torch is imported only to ask)."""
    if not device.startswith(("cuda", "mps")):
        return
    import torch

    if device == "mps":
        ok, there = torch.backends.mps.is_available(), "no MPS device"
    else:
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        index = int(device.split(":")[1]) if ":" in device else 0
        ok, there = index < count, f"{count} CUDA device(s)" if count else "no CUDA device"
    require(ok, "device", device, f"a device this machine has ({there}; use auto or cpu)")


def check_config(cfg: DictConfig) -> Config:
    """The composed config as checked dataclasses; raises :class:`~safedrive.common.errors.ConfigError` (one line)."""
    if OmegaConf.get_type(cfg) is not Config:  # a plain config: a saved config.yaml
        cfg = typed(cfg)
    check_keys(cfg)
    if "env" in cfg and "variant" in cfg:
        variant = OmegaConf.to_container(cfg.variant, resolve=False)
        check_road(str(cfg.env.id), variant, OmegaConf.to_container(cfg.env.config, resolve=True))  # type: ignore[arg-type]
    return OmegaConf.to_object(cfg)  # type: ignore[return-value]


def check_keys(node: DictConfig, prefix: str = "") -> None:
    """Every key of a schema node is a field of its dataclass: ``+ppo.lrr=1`` adds a key that Hydra lets in."""
    fields = getattr(OmegaConf.get_type(node), "__dataclass_fields__", None)
    if fields is None:
        return  # a free-form node (env.config: highway-env's own, which the backend checks)
    for key in node:
        if key not in fields:
            raise ConfigError(f"{prefix}{key} is not a known key; allowed: {', '.join(fields)}")
        child = node[key]
        if isinstance(child, DictConfig):
            check_keys(child, f"{prefix}{key}.")


def typed(plain: DictConfig) -> DictConfig:
    """A plain config (a saved ``config.yaml``) merged onto the schema, its backend onto that backend's."""
    node = OmegaConf.structured(Config)
    backend = registry().get(str(plain.get("backend", {}).get("name")))
    if backend is not None:
        node.backend = OmegaConf.structured(backend)
    return OmegaConf.merge(node, plain)


TYPE_NAMES = {int: "integer", float: "float", bool: "bool", str: "str"}


def _field_type(full_key: str) -> str | None:
    """The schema's type of ``full_key`` (``ppo.lr`` -> ``float``), or None where the schema has none."""
    node: Any = Config
    for part in full_key.split("."):
        node = _field_types(node).get(part)
    return TYPE_NAMES.get(node)


def _field_types(node: Any) -> dict[str, Any]:
    """A schema dataclass's fields and their (resolved) types; nothing for any other node."""
    return typing.get_type_hints(node) if dataclasses.is_dataclass(node) else {}


def describe_error(error: BaseException) -> str:
    """Hydra's and OmegaConf's composition errors as one line that names the key, from their attributes."""
    chain = [error]
    while chain[-1].__cause__ is not None or chain[-1].__context__ is not None:
        chain.append(chain[-1].__cause__ or chain[-1].__context__)  # type: ignore[arg-type]
    for cause in chain:
        if isinstance(cause, ConfigError):
            return str(cause)
        if isinstance(cause, MissingConfigException) and cause.missing_cfg_file:
            group, _, choice = cause.missing_cfg_file.rpartition("/")
            known = f"a known {group}" if "/" not in group else "known"
            return f"{group}={choice!r} is not {known}; allowed: {', '.join(cause.options or [])}"
        key = getattr(cause, "full_key", None)
        if not key:
            continue
        if isinstance(cause, (ConfigAttributeError, ConfigKeyError)):
            owner = getattr(cause, "object_type", None)
            fields = getattr(owner, "__dataclass_fields__", None)
            return f"{key} is not a known key; allowed: {', '.join(fields) if fields else allowed_keys(key)}"
        if isinstance(cause, MissingMandatoryValue):
            return f"{key} is missing; allowed: a config that sets every key of the schema"
        if isinstance(cause, ValidationError):
            kind = _field_type(key)
            must = f"of type {kind}" if kind else "of the schema's type"
            return f"{key}={str(cause.value)!r} is not allowed; {key} must be {must}"
    lines = [line.strip() for line in str(error).strip().splitlines() if line.strip()]
    return "; ".join(lines[:2])


def allowed_keys(full_key: str) -> str:
    """What the schema allows next to ``full_key``: ``ppo.lrr`` -> the fields of the ppo group."""
    parent = full_key.rsplit(".", 1)[0] if "." in full_key else ""
    if parent.startswith("hydra"):
        return f"the keys of {parent} (`python -m safedrive.train <its overrides> --cfg hydra` lists them)"
    if parent.startswith("env.config"):
        return "the keys of the scenario's highway-env config (a key conf/env does not set is added with +)"
    node: Any = Config
    for part in parent.split(".") if parent else []:
        node = _field_types(node).get(part)
    fields = _field_types(node)
    return ", ".join(fields) if fields else f"the keys that {parent} has in its YAML file (add one with +)"


def register() -> None:
    """Stores the schema: ``safedrive_schema`` for the primary config, ``schema/backend/<name>`` per backend."""
    store = ConfigStore.instance()
    store.store(name="safedrive_schema", node=Config)
    for name, node in registry().items():
        store.store(group="schema/backend", name=name, node=node)

"""The config schema: one dataclass per config group, registered in Hydra's ConfigStore.

The schema fixes the keys and their types; values live in ``conf/`` only (every field here is
``MISSING`` or a structural ``None``). Hydra then rejects an unknown key or a value of the wrong type,
in a YAML file or on the command line; :func:`safedrive.config.validate` checks the ranges.
"""

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING


@dataclass
class EnvConfig:
    id: str = MISSING
    deviation: str = MISSING
    max_lateral_offset: float = MISSING
    config: dict[str, Any] = field(default_factory=dict)  # highway-env's own config, checked against the env


@dataclass
class GymBackendConfig:
    name: str = MISSING
    num_workers: int = MISSING


@dataclass
class EnvPoolBackendConfig:
    name: str = MISSING
    num_envs: int = MISSING
    num_threads: int = MISSING


@dataclass
class RewardBlendConfig:
    alpha: float = MISSING
    collision_penalty: float = MISSING
    deviation_penalty: float = MISSING
    count: str = MISSING


@dataclass
class SafetyTerminateConfig:
    max_collisions: int = MISSING
    max_deviations: int | None = MISSING
    collision_penalty: float = MISSING
    deviation_penalty: float = MISSING
    safe_bonus: float = MISSING


@dataclass
class VariantConfig:
    name: str = MISSING
    reward_blend: RewardBlendConfig | None = None
    safety_terminate: SafetyTerminateConfig | None = None


@dataclass
class PPOConfig:
    total_frames: int = MISSING
    frames_per_batch: int = MISSING
    minibatch_size: int = MISSING
    num_epochs: int = MISSING
    lr: float = MISSING
    gamma: float = MISSING
    gae_lambda: float = MISSING
    clip_epsilon: float = MISSING
    entropy_coeff: float = MISSING
    critic_coeff: float = MISSING
    loss_critic_type: str = MISSING
    normalize_advantage: bool = MISSING
    max_grad_norm: float = MISSING


@dataclass
class ModelConfig:
    hidden_sizes: list[int] = MISSING
    activation: str = MISSING


@dataclass
class LoggerConfig:
    csv: bool = MISSING
    wandb: bool = MISSING
    project: str = MISSING


@dataclass
class CheckpointConfig:
    every_frames: int = MISSING


@dataclass
class Config:
    env: EnvConfig = MISSING
    backend: Any = MISSING  # GymBackendConfig or EnvPoolBackendConfig, set by each backend file
    variant: VariantConfig = MISSING
    ppo: PPOConfig = MISSING
    model: ModelConfig = MISSING
    logger: LoggerConfig = MISSING
    checkpoint: CheckpointConfig = MISSING
    seed: int = MISSING
    device: str = MISSING
    torch_threads: int = MISSING
    progress: bool = MISSING
    resume: str | None = None


BACKEND_SCHEMAS = {"gym": GymBackendConfig, "envpool": EnvPoolBackendConfig}


def register() -> None:
    """Stores the schema: ``safedrive_schema`` for the primary config, ``schema/backend/<name>`` per backend."""
    store = ConfigStore.instance()
    store.store(name="safedrive_schema", node=Config)
    for name, node in BACKEND_SCHEMAS.items():
        store.store(group="schema/backend", name=name, node=node)

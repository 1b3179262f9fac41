"""Shared helpers: composed configs for fast, real highway-env runs."""

from __future__ import annotations

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from safedrive.config import CONF_DIR

# The gym backend (the reference) on highway-fast-v0, highway-v0 with a coarser simulation (about 10x
# faster), with short episodes: a real highway-env env steps through many resets in a few seconds.
FAST = ["backend=gym", "env.id=highway-fast-v0", "env.config.duration=20"]
TINY_PPO = ["ppo.total_frames=64", "ppo.frames_per_batch=64", "ppo.minibatch_size=32", "ppo.num_epochs=2"]


def compose_cfg(*overrides: str) -> DictConfig:
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def plain(node: DictConfig) -> dict:
    return OmegaConf.to_container(node, resolve=True)

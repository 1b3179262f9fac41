"""Run directories: finding them, and the policy of a checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from torchrl.modules import ProbabilisticActor

from safedrive.agents.models import make_actor
from safedrive.config.errors import ConfigError
from safedrive.training.checkpoint import CHECKPOINT


def find_runs(path: Path) -> list[Path]:
    """``path`` itself if it holds a checkpoint, else its subdirectories that do (a multirun directory)."""
    if not path.is_dir():
        raise ConfigError(f"{path} is not a directory")
    if (path / CHECKPOINT).is_file():
        return [path]
    runs = sorted(sub for sub in path.iterdir() if (sub / CHECKPOINT).is_file())
    if not runs:
        raise ConfigError(f"no {CHECKPOINT} in {path} or in its subdirectories")
    return runs


def load_actor(state: dict[str, Any], obs_dim: int, n_actions: int) -> ProbabilisticActor:
    """The checkpoint's policy, rebuilt from its model config for an env of ``obs_dim`` / ``n_actions``."""
    model = state["config"]["model"]
    actor = make_actor(obs_dim, n_actions, model["hidden_sizes"], model["activation"], model.get("obs_norm", False))
    try:
        actor.load_state_dict(state["policy"])
    except RuntimeError as error:
        first = str(error).strip().splitlines()[-1].strip()
        raise ConfigError(
            f"the checkpoint's policy does not fit its config (observation {obs_dim}, {n_actions} actions): {first}"
        ) from None
    return actor.eval()


def policy_shape(state: dict[str, Any]) -> tuple[int, int]:
    """(observation size, number of actions) of a checkpoint's policy, read from its first and last layers."""
    weights = [value for key, value in state["policy"].items() if key.endswith("weight")]
    return weights[0].shape[1], weights[-1].shape[0]

"""The rules that join a road (``env.id``) to the rest of a config: the policies whose geometry is a straight road,
and the backend of a final evaluation. :mod:`safedrive.config.schema` applies them before any env is built."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from safedrive.common.errors import ConfigError
from safedrive.common.rules import require
from safedrive.envs.backend import registry
from safedrive.envs.highway import STRAIGHT_ROADS


def check_road(env_id: str, variant: dict[str, Any]) -> None:
    """A variant (its node unresolved: a reference policy's ``lanes_count`` names the road's) whose transforms or agent
    use a reference policy (the rule, the TTC shield, a teacher: their geometry is a straight road of parallel lanes)
    needs one of :data:`~safedrive.envs.highway.STRAIGHT_ROADS`."""
    targets = sorted({target for target in _targets(variant) if target.startswith("safedrive.policies.")})
    require(
        not targets or env_id in STRAIGHT_ROADS,
        "env.id",
        env_id,
        f"one of {', '.join(STRAIGHT_ROADS)} for variant={variant.get('name')}: its {', '.join(targets)} assumes a "
        "straight road of parallel lanes",
    )


def _targets(node: Any) -> list[str]:
    if isinstance(node, dict | DictConfig):
        found = [str(node["_target_"])] if "_target_" in node else []
        return found + [target for value in node.values() for target in _targets(value)]
    if isinstance(node, list | tuple):
        return [target for value in node for target in _targets(value)]
    return []


def check_final_backend(name: str, env_id: str, config: Any) -> None:
    """The final evaluation's backend must have the road: checked before training, not after it."""
    if not _has_road(name, env_id, config):
        others = [other for other in registry() if other != name and _has_road(other, env_id, config)]
        require(False, "final_eval.backend", name, f"a backend that has env.id={env_id}: {', '.join(others)}")


def _has_road(name: str, env_id: str, config: Any) -> bool:
    try:
        registry()[name].evaluation(1).check_env(env_id, config)
    except ConfigError:
        return False
    return True

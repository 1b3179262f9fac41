"""The rules that join a road (``env.id``) to the rest of a config: the policies whose geometry is a straight road,
and the backend of a final evaluation. :mod:`safedrive.config.schema` applies them before any env is built."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from safedrive.common.errors import ConfigError
from safedrive.common.rules import require
from safedrive.envs.backend import registry
from safedrive.envs.highway import CROSSING_EXITS, STRAIGHT_ROADS

# The roads each reference policy's geometry holds on: the gap rule is the crossing's; every other policy in
# safedrive.policies (the rule, the TTC shield, the teacher) is a straight road's of parallel lanes.
GAP_POLICIES = ("safedrive.policies.gap.GapRule", "safedrive.policies.gap.GapShield")
POLICY_ROADS = {target: ("intersection-v0",) for target in GAP_POLICIES}
STRAIGHT = "a straight road of parallel lanes"
GEOMETRY = {target: "the crossing of intersection-v0" for target in GAP_POLICIES}


def check_road(env_id: str, variant: dict[str, Any], env_config: dict[str, Any] | None = None) -> None:
    """A variant (its node unresolved: a reference policy's keys name the road's) whose transforms or agent use a
    reference policy needs a road that the policy's geometry holds on (:data:`POLICY_ROADS`; the others need one of
    :data:`~safedrive.envs.highway.STRAIGHT_ROADS`). The gap rule drives a fixed route: ``env.config.destination``
    must name an exit."""
    targets = sorted({target for target in _targets(variant) if target.startswith("safedrive.policies.")})
    for target in targets:
        roads = POLICY_ROADS.get(target, STRAIGHT_ROADS)
        require(
            env_id in roads,
            "env.id",
            env_id,
            f"one of {', '.join(roads)} for variant={variant.get('name')}: its {target} assumes "
            f"{GEOMETRY.get(target, STRAIGHT)}",
        )
    if set(GAP_POLICIES) & set(targets):
        destination = (env_config or {}).get("destination")
        require(
            destination in CROSSING_EXITS,
            "env.config.destination",
            destination,
            f"one of {', '.join(CROSSING_EXITS)} for variant={variant.get('name')}: its gap rule follows the ego's "
            "route to a known exit",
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

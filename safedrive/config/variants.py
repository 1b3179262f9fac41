"""Variants: what a ``conf/variant/<name>.yaml`` holds, how it is checked and built, and the registry.

A variant file names its env transforms and its agent as ``_target_`` nodes, which
``hydra.utils.instantiate`` builds::

    name: soft
    title: PPO-Soft
    colour: "#2ca02c"
    order: 1
    transforms:
      reward_blend:
        _target_: transforms.RewardBlend
        alpha: 0.3
        ...

Adding a variant is its YAML file and, at most, one module of its own (its transform or its agent).
The registry (:func:`registry`) reads every variant file's ``name``, ``title``, ``colour`` and ``order``,
so the report and the plots need no list of their own.
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import get_object, instantiate
from omegaconf import OmegaConf

from safedrive.common.errors import ConfigError

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
DEFAULT_AGENT = "safedrive.agents.ppo.PPOAgent"


@dataclass(frozen=True)
class VariantInfo:
    name: str
    title: str
    colour: str
    order: int


@cache
def registry(conf_dir: Path = CONF_DIR) -> dict[str, VariantInfo]:
    """Every variant of ``conf/variant/``, in display order."""
    infos = []
    for path in sorted((conf_dir / "variant").glob("*.yaml")):
        node = OmegaConf.load(path)
        infos.append(VariantInfo(str(node.name), str(node.title), str(node.colour), int(node.order)))
    return {info.name: info for info in sorted(infos, key=lambda info: (info.order, info.name))}


def title(name: str) -> str:
    info = registry().get(name)
    return info.title if info else name


def _target(node: Mapping[str, Any], key: str) -> Any:
    target = node.get("_target_")
    if not isinstance(target, str):
        raise ConfigError(f"{key}._target_ is missing; a {key} node names what builds it with _target_")
    hydra_utils = logging.getLogger("hydra.utils")
    level, hydra_utils.level = hydra_utils.level, logging.CRITICAL  # get_object logs each miss; ours is one line
    try:
        return get_object(target)
    except Exception:
        raise ConfigError(f"{key}._target_={target!r} is not allowed; {key}._target_ must be importable") from None
    finally:
        hydra_utils.setLevel(level)


def check_node(node: Mapping[str, Any], key: str) -> Any:
    """A ``_target_`` node: its keys against the target's signature, its values by building it; returns what it
    built. A nested ``_target_`` node, such as a shield's rule, is checked and built first, under its own key, and
    handed to its parent as built, so that each node is built once.

    Transforms and agents take only their hyperparameters when built, so building one is cheap and
    makes no env; the target checks its own arguments (:class:`~transforms.args.ArgumentError`).
    """
    parameters = inspect.signature(_target(node, key)).parameters
    allowed = [name for name, p in parameters.items() if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
    built = {}
    for name, value in node.items():
        if name != "_target_" and name not in allowed:
            raise ConfigError(f"{key}.{name} is not a known key; allowed: {', '.join(allowed)}")
        if isinstance(value, Mapping) and "_target_" in value:  # a nested node first, under its own key
            built[name] = check_node(value, f"{key}.{name}")
    return build(node, key, **built)


def build(node: Mapping[str, Any], key: str, **kwargs: Any) -> Any:
    """``instantiate(node)``; an argument the target refuses is one line naming ``key.<argument>``."""
    try:
        return instantiate(node, **kwargs)
    except InstantiationException as error:
        cause = error.__cause__
        if hasattr(cause, "line"):  # an ArgumentError (transforms.args): it names the argument
            raise ConfigError(cause.line(key)) from None
        raise ConfigError(f"{key}: {str(cause or error).strip().splitlines()[0]}") from None


def check_variant(transforms: Mapping[str, Any], agent: Mapping[str, Any]) -> None:
    for name, node in transforms.items():
        check_node(node, f"variant.transforms.{name}")
    check_node(agent, "variant.agent")


def build_agent(variant: Mapping[str, Any]) -> Any:
    """The variant's agent, with its hyperparameters (its networks come from its ``build``)."""
    return build(variant["agent"], "variant.agent")


def build_transforms(variant: Mapping[str, Any]) -> list[Any]:
    """The variant's env transforms, in chain order."""
    return [build(node, f"variant.transforms.{name}") for name, node in variant["transforms"].items()]

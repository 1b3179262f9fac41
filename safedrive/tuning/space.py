"""A study's search space: Optuna distributions over any config keys, read from YAML, and each trial's overrides.

One entry per config key, nested under ``study.space`` as the key is in the config (so that
``study.space.ppo.gamma.high=0.95`` overrides one bound, ``~study.space.model`` drops a group's entries and
``+study.space.ppo.clip_epsilon={type: float, low: 0.1, high: 0.3}`` adds one)::

    ppo:
      lr: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}
      num_epochs: {type: int, low: 4, high: 20}
    model:
      hidden_sizes: {type: categorical, choices: [[128, 64], [256, 256]]}

A categorical choice that is not a plain value (a list) is kept as its override text, since Optuna's choices are
``None``, bools, numbers and strings.

>>> dist = distribution("ppo.lr", {"type": "float", "low": 1e-4, "high": 1e-3, "log": True})
>>> type(dist).__name__, dist.log
('FloatDistribution', True)
>>> override("model.hidden_sizes", [256, 256]), override("ppo.gamma", 0.9), override("model.obs_norm", True)
('model.hidden_sizes=[256,256]', 'ppo.gamma=0.9', 'model.obs_norm=true')
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

from optuna.distributions import BaseDistribution, CategoricalDistribution, FloatDistribution, IntDistribution

from safedrive.common.errors import ConfigError
from safedrive.common.rules import require
from transforms.args import is_number

TYPES = {"float": ("low", "high", "log", "step"), "int": ("low", "high", "log", "step"), "categorical": ("choices",)}


def text(value: Any) -> str:
    """A value as Hydra's override grammar writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(text(item) for item in value) + "]"
    return str(value)


def override(key: str, value: Any) -> str:
    return f"{key}={text(value)}"


def _choice(value: Any) -> Any:
    return value if value is None or isinstance(value, (bool, int, float, str)) else text(value)


def distribution(key: str, entry: Mapping[str, Any]) -> BaseDistribution:
    """The Optuna distribution of one space entry; one line naming ``study.space.<key>`` if it is not one."""
    name = f"study.space.{key}"
    kind = entry.get("type") if isinstance(entry, Mapping) else None
    require(kind in TYPES, f"{name}.type", kind, f"one of {list(TYPES)}")
    unknown = sorted(set(entry) - {"type", *TYPES[kind]})
    if unknown:
        raise ConfigError(f"{name}.{unknown[0]} is not a known key; allowed: type, {', '.join(TYPES[kind])}")
    if kind == "categorical":
        choices = list(entry.get("choices") or [])
        require(bool(choices), f"{name}.choices", entry.get("choices"), "one or more values")
        return CategoricalDistribution([_choice(choice) for choice in choices])
    low, high, log, step = entry.get("low"), entry.get("high"), bool(entry.get("log", False)), entry.get("step")
    integer = kind == "int"
    for end, value in (("low", low), ("high", high)):
        ok = is_number(value) and (not integer or isinstance(value, int))
        require(ok, f"{name}.{end}", value, "an integer" if integer else "a finite number")
    require(low < high, f"{name}.high", high, f"> {name}.low={low} (an empty range otherwise)")
    require(not log or low > 0, f"{name}.low", low, "> 0 with log: true")
    require(step is None or not log, f"{name}.step", step, "null with log: true")
    if integer:
        return IntDistribution(int(low), int(high), log=log, step=int(step or 1))
    return FloatDistribution(float(low), float(high), log=log, step=step)


def space(entries: Mapping[str, Any]) -> dict[str, BaseDistribution]:
    """Every entry of ``study.space`` (a node with a ``type``) as a distribution, by its dotted config key.

    >>> list(space({"ppo": {"gamma": {"type": "float", "low": 0.8, "high": 0.99}}}))
    ['ppo.gamma']
    """
    found = dict(_entries(entries))
    require(bool(found), "study.space", dict(entries), "one or more config keys, each with a distribution")
    return {key: distribution(key, entry) for key, entry in found.items()}


def _entries(node: Mapping[str, Any], prefix: str = "") -> Iterator[tuple[str, Mapping[str, Any]]]:
    for key, value in node.items():
        if not isinstance(value, Mapping):
            raise ConfigError(
                f"study.space.{prefix}{key}={value!r} is not allowed; a space entry is a mapping with a type"
            )
        if "type" in value:
            yield f"{prefix}{key}", value
        else:
            yield from _entries(value, f"{prefix}{key}.")


def extremes(dist: BaseDistribution) -> list[Any]:
    """The values at the edges of a distribution (each choice of a categorical one): what the pre-check composes."""
    if isinstance(dist, CategoricalDistribution):
        return list(dist.choices)
    return [dist.low, dist.high]

"""The config's value checks: the rules of :mod:`transforms.args` (the one system that also checks the transforms'
arguments and the agents' keys), raised as :class:`~safedrive.common.errors.ConfigError` under a config key.
The rules themselves (``Number``, ``OneOf``, ``POSITIVE``, ...) are imported from :mod:`transforms.args`.

>>> from types import SimpleNamespace
>>> from transforms.args import Number
>>> check_table(SimpleNamespace(gamma=1.5), "ppo", {"gamma": Number(0, 1, low_open=True)})
Traceback (most recent call last):
...
safedrive.common.errors.ConfigError: ppo.gamma=1.5 is not allowed; ppo.gamma must be in (0, 1]
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from safedrive.common.errors import ConfigError
from transforms.args import ArgumentError, Rule


def require(ok: bool, key: str, value: Any, allowed: str) -> None:
    """Raises the one-line error ``key=value is not allowed; key must be allowed`` unless ``ok``."""
    if not ok:
        raise ConfigError(str(ArgumentError(key, value, allowed)))


def check_table(node: Any, prefix: str, table: Mapping[str, Rule]) -> None:
    """Checks each ``key: rule`` of ``table`` on the attributes (or items) of ``node``."""
    for key, rule in table.items():
        value = node.get(key) if isinstance(node, Mapping) else getattr(node, key)
        require(rule.allows(value), f"{prefix}.{key}" if prefix else key, value, rule.describe())

"""Declarative value ranges: a table of rules per config group, each failing with one line that names the key.

>>> from types import SimpleNamespace
>>> check_table(SimpleNamespace(gamma=1.5), "ppo", {"gamma": Number(0, 1, low_open=True)})
Traceback (most recent call last):
...
safedrive.config.errors.ConfigError: ppo.gamma=1.5 is not allowed; ppo.gamma must be in (0, 1]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from safedrive.config.errors import ConfigError


def require(ok: bool, key: str, value: Any, allowed: str) -> None:
    """Raises the one-line error ``key=value is not allowed; key must be allowed`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"{key}={value!r} is not allowed; {key} must be {allowed}")


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class Number:
    """A finite number in ``[low, high]`` (either end open or absent); ``integer`` for whole numbers."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False
    text: str | None = None  # how the rule reads in the error, when the default wording is not the clearest

    def allows(self, value: Any) -> bool:
        if not is_number(value) or (self.integer and not isinstance(value, int)):
            return False
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return not (self.high is not None and (value > self.high or (self.high_open and value == self.high)))

    def describe(self) -> str:
        if self.text:
            return self.text
        kind = "an integer " if self.integer else ""
        if self.low is not None and self.high is not None:
            left, right = "(" if self.low_open else "[", ")" if self.high_open else "]"
            return f"{kind}in {left}{_fmt(self.low)}, {_fmt(self.high)}{right}"
        if self.low is not None:
            return f"{kind}{'>' if self.low_open else '>='} {_fmt(self.low)}"
        if self.high is not None:
            return f"{kind}{'<' if self.high_open else '<='} {_fmt(self.high)}"
        return "a finite integer" if self.integer else "a finite number"


@dataclass(frozen=True)
class OneOf:
    """One of a fixed set of values."""

    choices: Sequence[Any]

    def allows(self, value: Any) -> bool:
        return value in self.choices

    def describe(self) -> str:
        return f"one of {list(self.choices)}"


@dataclass(frozen=True)
class Optional:
    """``None``, or a value the inner rule allows."""

    rule: Number | OneOf
    none: str = "null"

    def allows(self, value: Any) -> bool:
        return value is None or self.rule.allows(value)

    def describe(self) -> str:
        return f"{self.rule.describe()}, or {self.none}"


@dataclass(frozen=True)
class Check:
    """Any predicate, with the wording of what it allows."""

    predicate: Callable[[Any], bool]
    text: str

    def allows(self, value: Any) -> bool:
        try:
            return bool(self.predicate(value))
        except (TypeError, ValueError):
            return False

    def describe(self) -> str:
        return self.text


Rule = Number | OneOf | Optional | Check

POSITIVE_INT = Number(1, integer=True, text="a positive integer")
AT_LEAST_ONE = Number(1, integer=True, text=">= 1")
POSITIVE = Number(0, low_open=True)
NON_NEGATIVE = Number(0)
UNIT_OPEN_LOW = Number(0, 1, low_open=True)


def _fmt(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def check_table(node: Any, prefix: str, table: Mapping[str, Rule]) -> None:
    """Checks each ``key: rule`` of ``table`` on the attributes (or items) of ``node``."""
    for key, rule in table.items():
        value = node.get(key) if isinstance(node, Mapping) else getattr(node, key)
        require(rule.allows(value), f"{prefix}.{key}" if prefix else key, value, rule.describe())

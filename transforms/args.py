"""Value rules: the one system that checks the transforms' arguments, safedrive's config schema and its agents' keys.

A rule says which values it allows and how that reads in an error. :func:`check` raises :class:`ArgumentError`,
which names the argument, the value and what is allowed, so that a config layer can report it under its own key.
This module imports nothing heavy (no torch): checking a config stays quick.

Examples:
    >>> check("alpha", 0.3, Number(0, 1, high_open=True))
    0.3
    >>> check("alpha", 1.0, Number(0, 1, high_open=True))
    Traceback (most recent call last):
    ...
    transforms.args.ArgumentError: alpha=1.0 is not allowed; alpha must be in [0, 1)
    >>> check("count", "all", OneOf(("step", "cumulative")))
    Traceback (most recent call last):
    ...
    transforms.args.ArgumentError: count='all' is not allowed; count must be one of ['step', 'cumulative']
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "AT_LEAST_ONE",
    "NON_NEGATIVE",
    "POSITIVE",
    "POSITIVE_INT",
    "UNIT_OPEN_LOW",
    "ArgumentError",
    "Check",
    "Number",
    "OneOf",
    "Optional",
    "Rule",
    "check",
    "is_number",
]


class ArgumentError(ValueError):
    """An argument outside what its rule allows.

    Examples:
        >>> str(ArgumentError("alpha", 1.5, "in [0, 1)"))
        'alpha=1.5 is not allowed; alpha must be in [0, 1)'
        >>> ArgumentError("alpha", 1.5, "in [0, 1)").line("variant.transforms.blend")
        'variant.transforms.blend.alpha=1.5 is not allowed; variant.transforms.blend.alpha must be in [0, 1)'
    """

    def __init__(self, name: str, value: Any, allowed: str) -> None:
        super().__init__(f"{name}={value!r} is not allowed; {name} must be {allowed}")
        self.name, self.value, self.allowed = name, value, allowed

    def line(self, prefix: str) -> str:
        """The same message, with the argument named by its config key ``<prefix>.<name>``."""
        return str(ArgumentError(f"{prefix}.{self.name}" if prefix else self.name, self.value, self.allowed))


def is_number(value: Any) -> bool:
    """A finite int or float (a bool is not a number here)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _fmt(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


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
NON_NEGATIVE_INT = Number(0, integer=True, text="an integer >= 0")
BOOLEAN = Check(lambda value: isinstance(value, bool), "true or false")
UNIT_OPEN_LOW = Number(0, 1, low_open=True)


def check(name: str, value: Any, rule: Rule) -> Any:
    """``value`` if ``rule`` allows it; otherwise :class:`ArgumentError` naming ``name``."""
    if not rule.allows(value):
        raise ArgumentError(name, value, rule.describe())
    return value

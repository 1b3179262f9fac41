"""Argument checks for the transforms' constructors: a bad value raises :class:`ArgumentError`, which
names the argument, the value and what is allowed, so that a config layer can report it under its own key."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["ArgumentError", "check_number"]


class ArgumentError(ValueError):
    """A constructor argument outside what the transform allows.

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
        key = f"{prefix}.{self.name}"
        return f"{key}={self.value!r} is not allowed; {key} must be {self.allowed}"


def check_number(
    name: str, value: Any, allowed: str, low: float | None = None, high: float | None = None, integer: bool = False
) -> None:
    """A finite number (an ``int`` if ``integer``) with ``low <= value`` and ``value < high`` where given."""
    kinds = (int,) if integer else (int, float)
    ok = isinstance(value, kinds) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (low is None or value >= low) and (high is None or value < high)
    if not ok:
        raise ArgumentError(name, value, allowed)

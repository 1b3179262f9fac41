"""Config keys against the schema, and Hydra's multi-line errors as one line that names the key."""

from __future__ import annotations

import dataclasses
import re
import types
from collections.abc import Mapping
from typing import Any

from safedrive import schema
from safedrive.errors import ConfigError

BACKEND_KEYS = "name, num_workers (backend=gym); name, num_envs, num_threads (backend=envpool)"
ENV_CONFIG_KEYS = "the keys of the scenario's highway-env config (a key conf/env does not set is added with +)"


def _dataclass_of(annotation: Any) -> Any:
    """The dataclass in an annotation (``X`` or ``X | None``), or None."""
    if isinstance(annotation, types.UnionType):
        annotation = next((arg for arg in annotation.__args__ if arg is not type(None)), None)
    return annotation if dataclasses.is_dataclass(annotation) else None


def allowed_keys(full_key: str) -> str:
    """What the schema allows next to ``full_key``: ``ppo.lrr`` -> the fields of the ppo group."""
    parent = full_key.rsplit(".", 1)[0] if "." in full_key else ""
    if parent == "backend":
        return BACKEND_KEYS
    if parent.startswith("hydra"):
        return f"the keys of {parent} (`python -m safedrive.train <its overrides> --cfg hydra` lists them)"
    if parent.startswith("env.config"):
        return ENV_CONFIG_KEYS
    node: Any = schema.Config
    for part in parent.split(".") if parent else []:
        fields = {f.name: f.type for f in dataclasses.fields(node)}
        node = _dataclass_of(fields.get(part))
        if node is None:
            return "(none)"
    return ", ".join(f.name for f in dataclasses.fields(node))


def _check_node(node: Mapping[str, Any], dataclass: Any, prefix: str) -> None:
    fields = {f.name: f.type for f in dataclasses.fields(dataclass)}
    for key, value in node.items():
        full_key = f"{prefix}{key}"
        if key not in fields:
            raise ConfigError(f"{full_key} is not a known key; allowed: {', '.join(fields)}")
        inner = _dataclass_of(fields[key])
        if full_key == "backend":
            inner = schema.BACKEND_SCHEMAS.get(value.get("name")) if isinstance(value, Mapping) else None
        if inner is not None and isinstance(value, Mapping):
            _check_node(value, inner, f"{full_key}.")


def check_keys(cfg: Mapping[str, Any]) -> None:
    """Rejects a key the schema does not know, added ones (``+ppo.lrr=1``) included; ``env.config`` is the
    scenario's own (checked against highway-env by :func:`safedrive.config.check_scenario`)."""
    _check_node(cfg, schema.Config, "")


def one_line(error: BaseException) -> str:
    """Hydra's and OmegaConf's multi-line composition errors as one line that names the key."""
    causes = [error]
    while causes[-1].__cause__ is not None or causes[-1].__context__ is not None:
        causes.append(causes[-1].__cause__ or causes[-1].__context__)
    for cause in causes:
        full_key = getattr(cause, "full_key", None)
        message = str(getattr(cause, "msg", "") or "").strip().splitlines()
        if not full_key or not message:
            continue
        head = message[0]
        if "not in struct" in head or ("Key '" in head and "not" in head):
            return f"{full_key} is not a known key; allowed: {allowed_keys(full_key)}"
        value = re.search(r"Value '(.*?)' (?:of type '\w+' could not be converted to|is not a valid) (\w+)", head)
        if value:
            kind = value.group(2).lower()
            return f"{full_key}={value.group(1)!r} is not allowed; {full_key} must be of type {kind}"
        return f"{full_key}: {head}"
    text = str(error).strip()
    missing = re.search(
        r"Could not find '(.+)/([^/']+)'\s+Available options in '\1':\s+(.*?)(?:\nConfig search path|$)", text, re.S
    )
    if missing:
        options = ", ".join(missing.group(3).split())
        return f"{missing.group(1)}={missing.group(2)!r} is not known; allowed: {options}"
    ambiguous = re.match(r"Ambiguous value for argument '(.*?)'", text)
    if ambiguous:
        return f"{ambiguous.group(1)} gives several values: add -m to sweep them, or write a list as key=[a,b]"
    return "; ".join(line.strip() for line in text.splitlines()[:2] if line.strip())

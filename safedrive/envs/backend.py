"""The simulator backend protocol, and the registry of the backends that implement it.

A backend is one module in :mod:`safedrive.envs.backends` that names its class ``BACKEND``, and one YAML file,
``conf/backend/<name>.yaml``, whose defaults put that class under it as its schema (``/schema/backend/<name>``).
The class is a dataclass of the backend's keys; building it (``OmegaConf.to_object``) checks their ranges. The rest
of safedrive asks the object, never the backend's name.

>>> sorted(registry())
['envpool', 'gym']
>>> backend_class("gym").evaluation(8).batch
('num_workers', 1)
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any, ClassVar, Protocol

from safedrive.common.errors import ConfigError
from safedrive.envs import backends


class Backend(Protocol):
    """What the trainer, the schema, the evaluation and the fidelity check ask of a backend."""

    name: str
    # Keys that change how fast a run goes, never what it learns: a resume may change them, and the report pools
    # runs that differ in them.
    resource_keys: ClassVar[tuple[str, ...]]

    @property
    def batch(self) -> tuple[str, int]:
        """The key and the number of envs that a batch is spread over (frames per batch must divide by it)."""
        ...

    @property
    def env_threads(self) -> int:
        """The threads that step the envs in the training process."""
        ...

    @property
    def episode_workers(self) -> int:
        """The processes that step a one-env backend's episodes side by side (:mod:`safedrive.fidelity`)."""
        ...

    @classmethod
    def evaluation(cls, envs: int) -> Backend:
        """The backend that evaluates a policy, with up to ``envs`` envs side by side."""
        ...

    def capped(self, cpus: int) -> Backend:
        """This backend within a job's ``cpus``, with the same results."""
        ...

    def check_env(self, env_id: str, config: Mapping[str, Any]) -> None:
        """Raises :class:`~safedrive.common.errors.ConfigError` on a scenario or an ``env.config`` key that this
        backend cannot run (before any env is built)."""
        ...

    def make_base(self, env_cfg: Mapping[str, Any], render_mode: str | None = None) -> tuple[Any, list[Any]]:
        """The TorchRL env with the safety signals, and the transforms it needs before the common ones."""
        ...

    def collector(self, env_fn: Callable[[], Any], policy: Any, **common: Any) -> Any:
        """The TorchRL collector of this backend's envs; ``common`` are the collector's keywords."""
        ...


@cache
def registry() -> dict[str, type[Backend]]:
    """Every backend of :mod:`safedrive.envs.backends` (its public modules), by name."""
    found: dict[str, type[Backend]] = {}
    for module in pkgutil.iter_modules(backends.__path__):
        if not module.name.startswith("_"):
            cls = importlib.import_module(f"{backends.__name__}.{module.name}").BACKEND
            found[module.name] = cls
    return dict(sorted(found.items()))


def backend_class(name: str) -> type[Backend]:
    """The backend called ``name``; one line naming the known ones otherwise."""
    known = registry()
    if name not in known:
        raise ConfigError(f"backend.name={name!r} is not allowed; backend.name must be one of {list(known)}")
    return known[name]


def resource_keys() -> tuple[str, ...]:
    """Every backend's :attr:`Backend.resource_keys`, as config keys (``backend.num_threads``)."""
    return tuple(sorted({f"backend.{key}" for cls in registry().values() for key in cls.resource_keys}))

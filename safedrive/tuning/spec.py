"""A tuning study's settings (``conf/study/<name>.yaml``), checked before any trial starts.

Every trial is an ordinary training run: ``python -m safedrive.train`` with the study's ``train`` overrides, the
trial's sampled values and the study's objectives. The pre-check composes that config at the edges of every
distribution, so that an unknown key, a value a key cannot take or an objective that no evaluation writes is one
line before the study begins.
"""

from __future__ import annotations

import dataclasses
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from optuna.distributions import BaseDistribution

from safedrive.common.errors import ConfigError
from safedrive.common.rules import check_table, require
from safedrive.config.cli import composed
from safedrive.config.schema import check_objectives
from safedrive.config.variants import check_node
from safedrive.envs.backend import backend_class
from safedrive.training.resources import cpu_budget
from safedrive.tuning.space import extremes, override, space, text
from transforms.args import AT_LEAST_ONE


@dataclass
class StudySpec:
    """The keys of ``conf/study/<name>.yaml``; see ``conf/study/driver.yaml`` for what each means."""

    name: str
    dir: str
    n_trials: int
    n_jobs: int
    sampler: dict[str, Any]
    objectives: list[str]
    directions: list[str]
    train: list[str] = field(default_factory=list)
    space: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_table(self, "study", {"n_trials": AT_LEAST_ONE, "n_jobs": AT_LEAST_ONE})
        check_objectives(self.objectives, self.directions, "study")
        check_node(self.sampler, "study.sampler")

    @property
    def path(self) -> Path:
        return Path(self.dir)

    @property
    def storage(self) -> str:
        """Optuna's RDB storage: a SQLite file in the study's directory."""
        return f"sqlite:///{(self.path / 'study.db').resolve()}"

    @cached_property
    def distributions(self) -> dict[str, BaseDistribution]:
        """The space as Optuna distributions, parsed once."""
        return space(self.space)

    def trial_overrides(self, params: Mapping[str, Any]) -> list[str]:
        """A trial's training overrides: the study's (less the keys the trial samples), the trial's values, and
        what the run returns."""
        returns = [f"tune.objectives={text(self.objectives)}", f"tune.directions={text(self.directions)}"]
        return [*self.fixed(params), *(override(key, value) for key, value in params.items()), *returns]

    def fixed(self, params: Mapping[str, Any]) -> list[str]:
        """The study's ``train`` overrides whose keys the trial does not sample."""
        return [word for word in self.train if word.split("=", 1)[0].lstrip("+~") not in params]


def load_spec(cfg: DictConfig) -> StudySpec:
    """The composed ``study`` node as a checked :class:`StudySpec`; one line on a bad key or value."""
    node = OmegaConf.to_container(cfg.study, resolve=True)
    known = [f.name for f in dataclasses.fields(StudySpec)]
    unknown = sorted(set(node) - set(known))
    if unknown:
        raise ConfigError(f"study.{unknown[0]} is not a known key; allowed: {', '.join(known)}")
    missing = [name for name in known[:7] if name not in node]
    if missing:
        raise ConfigError(f"study.{missing[0]} is missing; allowed: a study that sets {', '.join(known)}")
    return StudySpec(**node)


def check_trials(spec: StudySpec) -> list[str]:
    """Composes and checks a trial's config at the edges of every distribution; returns the trials' resource
    overrides, which cap each trial at its share of the CPUs (as the launchers do)."""
    distributions = spec.distributions
    cfg = _compose(spec, {}, "study.train")
    final = cfg.final_eval.episodes
    require(final > 0, "final_eval.episodes", final, "> 0 in study.train: the trials' objectives come from it")
    for key, dist in distributions.items():  # one key at a time, the others as study.train leaves them
        for value in extremes(dist):
            _compose(spec, {key: value}, f"study.space.{key}")
    return resources(cfg, spec.n_jobs)


def _compose(spec: StudySpec, params: Mapping[str, Any], where: str) -> DictConfig:
    try:
        return composed(spec.trial_overrides(params))
    except ConfigError as error:
        raise ConfigError(f"{where}: {error}") from None


def resources(cfg: DictConfig, n_jobs: int, cpus: int | None = None) -> list[str]:
    """``torch_threads`` and the backend's resource keys capped at ``cpus // n_jobs`` (none for one job)."""
    if n_jobs == 1:
        return []
    share = max(1, (cpus or cpu_budget(None)) // n_jobs)
    keys = ["torch_threads", *(f"backend.{key}" for key in backend_class(cfg.backend.name).resource_keys)]
    return [f"{key}={min(share, int(OmegaConf.select(cfg, key)))}" for key in keys]


def retrain_command(spec: StudySpec, params: Mapping[str, Any], number: int, seeds: Sequence[int]) -> str:
    """The command that trains a chosen trial's config again, with more seeds."""
    sweep = spec.path / "retrain" / f"trial_{number:03d}"
    words = [*spec.fixed(params), *(override(k, v) for k, v in params.items())]
    words += [f"seed={','.join(map(str, seeds))}", f"hydra.sweep.dir={sweep}"]
    return "python -m safedrive.train -m " + " ".join(shlex.quote(word) for word in words)

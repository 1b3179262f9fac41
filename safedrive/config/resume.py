"""Resume rules: which checkpoint a run continues from, with which config, and what a resume may change.

A run resumes in two ways: ``resume=<run dir>`` continues that run with its saved ``config.yaml``; a run
directory (a relaunched sweep's job) that already holds a checkpoint of the same config continues by
itself. The envs' simulator state is not restored (EnvPool's C++ state cannot be saved; highway-env's
would need pickled objects): a resumed run starts new episodes, with the collector seeded by
``(seed + frames) * envs`` (``training.trainer.collector_seed``), so it is deterministic but not the same run as
one never killed.
"""

from __future__ import annotations

import fcntl
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint
from safedrive.config.saved import load_saved
from safedrive.config.schema import check_config, describe_error, typed
from safedrive.envs.backend import resource_keys

# May differ on resume: they change the display, the device, the thread count, whether the loss is compiled or
# which snapshots are kept, not what the run learns (beyond float rounding). A saved config that predates one of
# them takes this command's.
RESUME_OVERRIDES = (
    "progress", "device", "torch_threads", "ppo.compile", "final_eval", "tune", "checkpoint.keep_frames"
)  # fmt: skip
RESUME_KEYS = ("policy", "critic", "optimizer", "rng", "history", "complete")


def not_results() -> tuple[str, ...]:
    """The keys that change neither what a run learns nor its results: the resume itself, what a resume may change,
    and the backends' resource keys (capped per job at its CPUs). The seeds of one config differ only in these and
    in ``seed``."""
    return ("resume", *RESUME_OVERRIDES, *resource_keys())


def config_difference(saved: Mapping[str, Any], current: Mapping[str, Any], prefix: str = "") -> str | None:
    """The first key where two plain configs differ, as ``key: saved there, current here``; None if equal."""
    for key in sorted(set(saved) | set(current), key=str):
        if f"{prefix}{key}" in not_results():
            continue
        a, b = saved.get(key, "<absent>"), current.get(key, "<absent>")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            found = config_difference(a, b, f"{prefix}{key}.")
            if found:
                return found
        elif a != b:
            return f"{prefix}{key}: {a!r} there, {b!r} here"
    return None


def _may_change(key: str) -> bool:
    """A key of :data:`RESUME_OVERRIDES`, or one of Hydra's own (``hydra.run.dir``, ``hydra/launcher``), which
    are not in the run's config."""
    if key.startswith(("hydra.", "hydra/")):
        return True
    return any(key == allowed or key.startswith(f"{allowed}.") for allowed in RESUME_OVERRIDES)


def with_current(saved: DictConfig, cfg: DictConfig) -> DictConfig:
    """``saved`` with this command's value of each key that may differ on resume (:data:`RESUME_OVERRIDES`)."""
    for key in RESUME_OVERRIDES:
        OmegaConf.update(saved, key, OmegaConf.select(cfg, key), force_add=True)
    return saved


def check_resume(run_dir: Path, overrides: Sequence[str], cfg: DictConfig) -> None:
    """``resume=<run_dir>`` needs a checkpoint and a saved config there, and no overrides that change results."""
    if not (run_dir / CHECKPOINT).is_file():
        raise ConfigError(f"resume={str(run_dir)!r}: no {CHECKPOINT} in {run_dir}")
    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"resume={str(run_dir)!r}: no config.yaml in {run_dir}")
    changed = [o for o in overrides if not _may_change(o.split("=")[0].lstrip("+~"))]
    if changed:
        raise ConfigError(
            f"resume={str(run_dir)!r} continues that run's saved config; drop {' '.join(changed)} "
            f"(allowed with resume: {', '.join(RESUME_OVERRIDES)}, and Hydra's own hydra.*)"
        )
    try:
        check_config(typed(with_current(load_saved(run_dir), cfg)))
    except ConfigError as error:
        raise ConfigError(f"resume={str(run_dir)!r}: its config.yaml: {error}") from None
    except Exception as error:  # a config.yaml that is not one of this safedrive's
        raise ConfigError(f"resume={str(run_dir)!r}: its config.yaml: {describe_error(error)}") from None


def resume_config(cfg: DictConfig, run_dir: Path) -> DictConfig:
    """The saved config of ``run_dir``, with this command's values of :data:`RESUME_OVERRIDES`."""
    saved = with_current(load_saved(run_dir), cfg)
    saved.resume = None
    return typed(saved)


def load_resume_state(run_dir: Path, config: Mapping[str, Any]) -> dict[str, Any] | None:
    """The checkpoint to continue from, or None for a fresh run; refuses a checkpoint of another config."""
    path = run_dir / CHECKPOINT
    if not path.is_file():
        return None
    state = load_checkpoint(path)
    missing = [key for key in RESUME_KEYS if key not in state]
    if missing:
        raise ConfigError(
            f"{path} cannot be resumed: it lacks {', '.join(missing)} (a checkpoint of an older safedrive)"
        )
    difference = config_difference(state["config"], config)
    if difference:
        raise ConfigError(
            f"{run_dir} holds a checkpoint of another config ({difference}); resume it with "
            f"resume={run_dir} or train in another directory"
        )
    return state


@contextmanager
def run_lock(run_dir: Path) -> Iterator[None]:
    """One training process per run directory (a relaunch while the first still runs, an overlapping requeue).

    The lock is the kernel's (``flock``): it goes with the process, ``kill -9`` included.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    with (run_dir / ".lock").open("w") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"{run_dir} is in use: another process is training in it") from None
        yield


def check_free(run_dir: Path) -> None:
    """Refuses, before Hydra writes its record there, a run directory that another trainer holds."""
    lock = run_dir / ".lock"
    if not lock.is_file():
        return
    with lock.open("r") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigError(f"{run_dir} is in use: another process is training in it") from None
        fcntl.flock(handle, fcntl.LOCK_UN)

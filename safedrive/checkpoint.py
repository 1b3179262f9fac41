"""Checkpoints that a run resumes from after a kill, and the log repair that keeps every step once.

A checkpoint holds the policy, critic and optimiser, the frames collected, the torch / numpy / Python
RNG states, and every metric row so far (a few kB). It is written to a temporary file and renamed, so a
kill leaves either the old checkpoint or the new one. Rows reach the loggers only after the checkpoint
that covers them is on disk, so no logger holds a step that a resumed run collects again; on resume,
:func:`repair_logs` adds the rows a logger lost (wandb writes from a buffer that a kill loses).

What is not restored: the envs' simulator state (EnvPool's C++ state cannot be saved; highway-env's would
need pickled objects). A resumed run starts fresh episodes, with the collector seeded by
``seed + frames``: a resumed run is deterministic, but it is not the same run as one never killed.
"""

from __future__ import annotations

import fcntl
import os
import random
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf

from safedrive.errors import ConfigError
from safedrive.loggers import wandb_steps
from safedrive.runs import CHECKPOINT, load_checkpoint

# May differ on resume: they change the display, the device or the thread count, not the config.
RESUME_OVERRIDES = ("progress", "device", "torch_threads")
RESUME_KEYS = ("policy", "critic", "optimizer", "rng", "history", "complete")


def rng_state() -> dict[str, Any]:
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, state, python_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": pos, "has_gauss": has_gauss},
        "numpy_gauss": float(gauss),
        "python": {"version": version, "state": torch.tensor(state, dtype=torch.int64), "gauss": python_gauss},
    }


def set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state(
        (n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], state["numpy_gauss"])
    )
    p = state["python"]
    random.setstate((p["version"], tuple(int(x) for x in p["state"].tolist()), p["gauss"]))


def save_checkpoint(path: Path, modules: Mapping[str, Any], config: dict, frames: int, **extra: Any) -> None:
    """Writes ``path`` atomically: a temporary file in the same directory, then a rename."""
    state = {name: module.state_dict() for name, module in modules.items()}
    state |= {"config": config, "frames": frames, "rng": rng_state(), **extra}
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("wb") as handle:
        torch.save(state, handle)
        handle.flush()
        os.fsync(handle.fileno())  # on disk before the rename makes it the checkpoint
    tmp.replace(path)


def config_difference(saved: Mapping[str, Any], current: Mapping[str, Any], prefix: str = "") -> str | None:
    """The first key where two plain configs differ, as ``key: saved there, current here``; None if equal."""
    for key in sorted(set(saved) | set(current), key=str):
        if not prefix and key in (*RESUME_OVERRIDES, "resume"):
            continue
        a, b = saved.get(key, "<absent>"), current.get(key, "<absent>")
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            found = config_difference(a, b, f"{prefix}{key}.")
            if found:
                return found
        elif a != b:
            return f"{prefix}{key}: {a!r} there, {b!r} here"
    return None


def check_resume(run_dir: Path, overrides: Sequence[str]) -> None:
    """``resume=<run_dir>`` needs a checkpoint and a saved config there, and no overrides that change results."""
    if not (run_dir / CHECKPOINT).is_file():
        raise ConfigError(f"resume={str(run_dir)!r}: no {CHECKPOINT} in {run_dir}")
    if not (run_dir / "config.yaml").is_file():
        raise ConfigError(f"resume={str(run_dir)!r}: no config.yaml in {run_dir}")
    changed = [o for o in overrides if o.split("=")[0].lstrip("+~") not in RESUME_OVERRIDES]
    if changed:
        raise ConfigError(
            f"resume={str(run_dir)!r} continues that run's saved config; drop {' '.join(changed)} "
            f"(allowed with resume: {', '.join(RESUME_OVERRIDES)})"
        )
    from safedrive.config import validate  # here: safedrive.config imports this module
    from safedrive.keys import one_line

    try:
        validate(OmegaConf.load(run_dir / "config.yaml"))
    except ConfigError as error:
        raise ConfigError(f"resume={str(run_dir)!r}: its config.yaml: {error}") from None
    except Exception as error:  # a config.yaml that is not one of this safedrive's
        raise ConfigError(f"resume={str(run_dir)!r}: its config.yaml: {one_line(error)}") from None


def resume_config(cfg: Any, run_dir: Path) -> Any:
    """The saved config of ``run_dir``, with this command's progress, device and thread settings."""
    saved = OmegaConf.load(run_dir / "config.yaml")
    for key in RESUME_OVERRIDES:
        saved[key] = cfg[key]
    saved.resume = None
    return saved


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


def whole_rows(path: Path) -> list[tuple[int, str]]:
    """The ``step,value`` rows of a CSV file that were written whole (a kill can cut the last one)."""
    rows = []
    for line in path.read_text().splitlines(keepends=True):
        step, _, value = line.rstrip("\n").partition(",")
        try:
            float(value)
            rows.append((int(step), line))
        except ValueError:
            continue
        if not line.endswith("\n"):
            rows.pop()
    return rows


def truncate_csv(csv_dir: Path, after: int) -> None:
    """Keeps, in every CSV file under ``csv_dir``, the whole rows up to step ``after``."""
    for path in csv_dir.rglob("*.csv"):
        rows = [line for step, line in whole_rows(path) if step <= after]
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text("".join(rows))
        tmp.replace(path)


def csv_steps(csv_dir: Path) -> list[int]:
    """The steps of the ``frames`` CSV file: it is written last in each row, so its rows are whole ones."""
    path = csv_dir / "frames.csv"
    return [step for step, _ in whole_rows(path)] if path.is_file() else []


def repair_logs(run_dir: Path, history: Sequence[tuple[int, Mapping[str, float]]], logger: Any) -> int:
    """Makes each logger hold every row of ``history`` (the checkpoint's rows) once; returns the rows re-logged.

    Each logger writes rows in step order, so a kill can only cut the end: CSV rows past the last whole
    row are dropped, and the rows after what each logger holds are logged again (wandb writes from a
    buffer, so a kill may lose its last rows; the re-logged ones go into the resumed segment).
    """
    csv_dir = run_dir / "csv" / "scalars"
    last = history[-1][0] if history else 0
    whole = [step for step in csv_steps(csv_dir) if step <= last]
    truncate_csv(csv_dir, after=max(whole, default=0))
    held = {"csv": max(whole, default=0), "wandb": max(wandb_steps(run_dir), default=0)}
    replayed = 0
    for step, metrics in history:
        for name in logger.loggers:
            if step > held[name]:
                logger.log_scalars(metrics, step=step, only=name)
                replayed += 1
    return replayed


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

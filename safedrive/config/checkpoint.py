"""Checkpoints: written atomically every ``checkpoint.every_frames``, read back without executing pickled code.

A checkpoint holds the agent's modules (policy, critic, optimiser, and whatever else the variant's agent
keeps), the frames collected, the torch / numpy / Python RNG states, the config and every metric row so
far (a few kB). It is written to a temporary file, fsynced, and renamed, so a kill leaves either the old
checkpoint or the new one. torch is imported where it is used, so that checking a command line stays quick.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import random
import re
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from safedrive.common.errors import ConfigError
from safedrive.config.saved import upgrade

CHECKPOINT = "checkpoint.pt"
FORMAT = 2  # the layout of a checkpoint; load_checkpoint reads this one only
CONFIG_KEYS = ("env", "backend", "variant", "model", "ppo", "seed")


def rng_state() -> dict[str, Any]:
    import numpy as np
    import torch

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
    import numpy as np
    import torch

    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state(
        (n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], state["numpy_gauss"])
    )
    p = state["python"]
    random.setstate((p["version"], tuple(int(x) for x in p["state"].tolist()), p["gauss"]))


def save_checkpoint(path: Path, state: Mapping[str, Any], config: dict, frames: int, **extra: Any) -> None:
    """Writes ``path`` atomically: a temporary file in the same directory, fsynced, then a rename.

    A failed write (an unwritable directory, a full disk) removes the temporary file, leaves the last
    checkpoint as it was, and raises one line naming the path and the OS's reason.
    """
    import torch

    state = {**state, "config": config, "frames": frames, "rng": rng_state(), **extra, "format": FORMAT}
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with tmp.open("wb") as handle:
            torch.save(state, handle)
            handle.flush()
            os.fsync(handle.fileno())  # on disk before the rename makes it the checkpoint
        tmp.replace(path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        cause = os_error(error)
        if cause is None:
            raise
        raise ConfigError(f"cannot write the checkpoint {path}: {cause.strerror or cause}") from None


def os_error(error: BaseException) -> OSError | None:
    """The OSError behind ``error`` (torch's writer may wrap it in a RuntimeError), or None."""
    while error is not None and not isinstance(error, OSError):
        error = error.__cause__ or error.__context__
    return error


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Reads a checkpoint with ``weights_only=True``: tensors and plain containers only.

    Anything else at ``path`` (no file, a directory, an empty, cut or foreign file, a checkpoint of
    another safedrive version) raises one line saying so.
    """
    state = read_state(path)
    if not isinstance(state, dict):
        raise ConfigError(f"{path} is not a safedrive checkpoint: it holds a {type(state).__name__}, not a dict")
    missing = [key for key in ("policy", "config", "frames") if key not in state]
    if missing:
        raise ConfigError(f"{path} is not a safedrive checkpoint: it lacks {', '.join(missing)}")
    if state.get("format") != FORMAT:
        found = state.get("format", "missing")
        raise ConfigError(f"{path} was written by another safedrive version (format {found}, this one reads {FORMAT})")
    if not isinstance(state["config"], Mapping):
        raise ConfigError(f"{path} comes from an incompatible config: its config is a {type(state['config']).__name__}")
    absent = [key for key in CONFIG_KEYS if key not in state["config"]]
    if absent:
        raise ConfigError(f"{path} comes from an incompatible config: it lacks {', '.join(absent)}")
    state["config"] = upgrade(state["config"])  # an older layout's _target_ paths, as today's
    return state


def read_state(path: Path) -> Any:
    """What ``torch.load(weights_only=True)`` reads from ``path``; one line for a file it cannot read."""
    import torch

    if path.is_dir():
        raise ConfigError(f"{path} is a directory, not a checkpoint file")
    if not path.is_file():
        raise ConfigError(f"no checkpoint at {path}")
    try:
        handle = path.open("rb")
        empty = os.fstat(handle.fileno()).st_size == 0
    except OSError as error:
        raise ConfigError(f"cannot read the checkpoint {path}: {error.strerror or error}") from None
    with handle, warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning, module=r"torch\b")  # e.g. "pickle protocol 4"
        if empty:
            raise ConfigError(f"{path} is empty, not a checkpoint")
        try:
            return torch.load(handle, weights_only=True, map_location="cpu")
        except pickle.UnpicklingError as error:
            raise ConfigError(refusal(path, error)) from None
        except Exception as error:  # a cut or foreign file fails anywhere in torch's reader, with any type
            raise ConfigError(
                f"{path} is not a readable checkpoint (cut short, or not a torch file): {reason(error)}"
            ) from None


def refusal(path: Path, error: pickle.UnpicklingError) -> str:
    """The weights-only unpickler's refusal, in one line: the global it refused, or the pickle opcode."""
    found = re.search(r"Unsupported (?:global: GLOBAL (\S+)|operand (\S+))", str(error))
    if found and found.group(1):
        return f"{path} holds objects other than tensors and plain containers ({found.group(1)}); not loading it"
    detail = f"pickle opcode {found.group(2)}" if found else reason(error)
    return (
        f"{path} holds objects other than tensors and plain containers, or is not a torch file ({detail}); "
        "not loading it"
    )


def reason(error: BaseException) -> str:
    """``Type: first sentence`` of an error, on one line."""
    lines = str(error).strip().splitlines()
    first = lines[0].split(". ")[0].strip() if lines else ""
    return f"{type(error).__name__}: {first}" if first else type(error).__name__


def find_runs(path: Path) -> list[Path]:
    """``path`` itself if it holds a checkpoint, else its subdirectories that do (a multirun directory)."""
    if not path.is_dir():
        raise ConfigError(f"{path} is not a directory")
    if (path / CHECKPOINT).is_file():
        return [path]
    runs = sorted(sub for sub in path.iterdir() if (sub / CHECKPOINT).is_file())
    if not runs:
        raise ConfigError(f"no {CHECKPOINT} in {path} or in its subdirectories")
    return runs


def checked_runs(path: Path) -> list[Path]:
    """The runs under ``path`` (:func:`find_runs`), each checkpoint loaded once, so that a bad one fails before
    the first run's work starts."""
    runs = find_runs(path)
    for run in runs:
        load_checkpoint(run / CHECKPOINT)
    return runs

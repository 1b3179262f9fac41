"""CPU threads per job, so that parallel sweep jobs do not oversubscribe the machine.

A job runs two thread pools one after the other: EnvPool's (collection) and torch's (the PPO update).
Each is capped at the job's share of the CPUs:

- Hydra's basic launcher runs jobs one at a time: the whole machine;
- joblib (``hydra/launcher=joblib``) runs ``n_jobs`` at once (-1: one per CPU): ``cpus // n_jobs``;
- submitit (``submitit_local``, ``submitit_slurm``): ``cpus_per_task`` (1 when unset).

EnvPool's thread count does not change its results; torch's can change the float rounding of the
update. The cap is for speed.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any


def cpu_budget(launcher: Mapping[str, Any] | None, cpus: int | None = None) -> int:
    """The CPUs one job may use under ``launcher`` (Hydra's ``hydra.launcher`` node)."""
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    target = str((launcher or {}).get("_target_", ""))
    if "JoblibLauncher" in target:
        n_jobs = int(launcher.get("n_jobs", -1))
        parallel = n_jobs if n_jobs > 0 else max(1, cpus + 1 + n_jobs)
        return max(1, cpus // parallel)
    if "submitit" in target:
        return int(launcher.get("cpus_per_task") or 1)
    return cpus

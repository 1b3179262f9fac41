"""A Slurm preemption's stop: the job requeues itself, so that Slurm runs it again.

Under ``PreemptMode=REQUEUE`` with a ``GraceTime``, Slurm sends SIGCONT and SIGTERM to a job's steps as soon as it
picks the job for preemption, and requeues the job itself only where it is still running when the grace time ends.
safedrive's job stops at once on SIGTERM (its checkpoint is on disk), so its batch script ends first, with exit 143,
and Slurm marks it FAILED: it would never run again. So on SIGTERM the stop handling asks the controller about its
own job (``scontrol show job``): one still RUNNING with a ``PreemptTime`` and ``Requeue=1`` is being preempted, and
:func:`requeue_if_preempted` requeues it (``scontrol requeue``) before the process exits; the preempting job then
starts at once, not at the grace time's end. A ``scancel`` (the job is COMPLETING) and an ``scontrol requeue``
(requeued already) are left as they are, and so is a process outside Slurm (no ``SLURM_JOB_ID``).

submitit's own path, USR2 at the time limit (``signal_delay_s`` before it) or at a preemption on a cluster with
``PreemptParameters=send_user_signal``, checkpoints the launcher's job and requeues it: :func:`stop_after` wraps
that handler so that the job then stops with safedrive's one line, not submitit's bare exit.

Examples:
    >>> line = "JobId=150 JobName=x JobState=RUNNING Reason=None Requeue=1 PreemptTime=2026-12-24T17:11:13 Foo=a"
    >>> preempted(line)
    True
    >>> preempted(line.replace("RUNNING", "COMPLETING")), preempted(line.replace("Requeue=1", "Requeue=0"))
    (False, False)
    >>> preempted("JobId=149 JobState=RUNNING Requeue=1 PreemptTime=None")
    False
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Callable, Mapping
from typing import Any

from safedrive.common.errors import Terminated

FIELD = re.compile(r"(\w+)=(\S*)")


def job_fields(line: str) -> dict[str, str]:
    """One line of ``scontrol show job --oneliner`` as its ``Key=value`` fields (a value ends at a space)."""
    return dict(FIELD.findall(line))


def preempted(job: str) -> bool:
    """Whether ``scontrol show job --oneliner``'s line for a job says that it runs under a preemption's grace time,
    requeueable."""
    fields = job_fields(job)
    return (
        fields.get("JobState") == "RUNNING"
        and fields.get("PreemptTime", "None") not in ("None", "Unknown", "")
        and fields.get("Requeue") == "1"
    )


def requeue_if_preempted(environ: Mapping[str, str] = os.environ) -> bool:
    """Requeues this process's Slurm job where Slurm is preempting it; returns whether it did."""
    job_id = environ.get("SLURM_JOB_ID")
    if not job_id or shutil.which("scontrol") is None:
        return False
    try:
        show = ["scontrol", "show", "job", "--oneliner", job_id]
        if not preempted(subprocess.run(show, capture_output=True, text=True, timeout=10).stdout):
            return False
        return subprocess.run(["scontrol", "requeue", job_id], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def stop_after(handler: Callable[[int, Any], None]) -> Callable[[int, Any], None]:
    """``handler`` (submitit's USR2 handler: checkpoint, requeue, exit), with its exit turned into
    :class:`~safedrive.common.errors.Terminated`, so that the run stops with its one line. Its errors (submitit's
    ``timed-out too many times``) pass unchanged.

    Examples:
        >>> import signal, sys
        >>> def requeue(signum, frame):
        ...     sys.exit(-1)
        >>> try:
        ...     stop_after(requeue)(signal.SIGUSR2, None)
        ... except Terminated as stop:
        ...     print(signal.Signals(stop.signum).name)
        SIGUSR2
    """

    def stop(signum: int, frame: Any) -> None:
        try:
            handler(signum, frame)
        except SystemExit:
            raise Terminated(signum) from None

    return stop

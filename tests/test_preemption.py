"""The stop handling's side of a Slurm preemption (``safedrive/training/preemption.py``), against a stand-in
``scontrol`` that answers with a given job line and records its calls. ``tests/test_slurm.py`` preempts a job on a
real cluster."""

from __future__ import annotations

import os
import signal
import sys
from pathlib import Path

import pytest

from safedrive.common.errors import Terminated
from safedrive.training.preemption import requeue_if_preempted, stop_after

pytestmark = pytest.mark.slow  # each test runs the stand-in scontrol

PREEMPTED = "JobId=7 JobName=x JobState=RUNNING Reason=None Requeue=1 Restarts=0 PreemptTime=2026-12-24T17:11:13"


def stand_in(tmp_path: Path, job_line: str, requeue_exit: int = 0) -> dict[str, str]:
    """A PATH whose ``scontrol`` prints ``job_line`` for ``show job`` and exits ``requeue_exit`` for ``requeue``,
    writing each call to ``calls``."""
    script = tmp_path / "bin" / "scontrol"
    script.parent.mkdir()
    script.write_text(
        "#!/bin/sh\n"
        f'echo "$@" >> {tmp_path / "calls"}\n'
        f'if [ "$1" = requeue ]; then exit {requeue_exit}; fi\n'
        f"echo '{job_line}'\n"
    )
    script.chmod(0o755)
    return {"PATH": f"{script.parent}{os.pathsep}{os.environ['PATH']}"}


def calls(tmp_path: Path) -> list[str]:
    path = tmp_path / "calls"
    return path.read_text().splitlines() if path.exists() else []


def test_a_preempted_job_is_requeued_by_its_own_id(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", stand_in(tmp_path, PREEMPTED)["PATH"])
    assert requeue_if_preempted({"SLURM_JOB_ID": "7"})
    assert calls(tmp_path) == ["show job --oneliner 7", "requeue 7"]


@pytest.mark.parametrize(
    "line",
    [
        PREEMPTED.replace("RUNNING", "COMPLETING"),  # scancel: the job is ending
        PREEMPTED.replace("PreemptTime=2026-12-24T17:11:13", "PreemptTime=None"),  # a kill or scontrol requeue
        PREEMPTED.replace("Requeue=1", "Requeue=0"),  # sbatch --no-requeue
        "slurm_load_jobs error: Invalid job id specified",
    ],
    ids=["cancelled", "not-preempted", "no-requeue", "unknown-job"],
)
def test_a_job_that_is_not_being_preempted_is_left_alone(tmp_path, monkeypatch, line):
    monkeypatch.setenv("PATH", stand_in(tmp_path, line)["PATH"])
    assert not requeue_if_preempted({"SLURM_JOB_ID": "7"})
    assert calls(tmp_path) == ["show job --oneliner 7"]


def test_outside_slurm_nothing_is_asked_and_a_refused_requeue_reports_false(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", stand_in(tmp_path, PREEMPTED, requeue_exit=1)["PATH"])
    assert not requeue_if_preempted({})
    assert calls(tmp_path) == []
    assert not requeue_if_preempted({"SLURM_JOB_ID": "7"})
    assert calls(tmp_path) == ["show job --oneliner 7", "requeue 7"]


def test_submitits_exit_becomes_a_stop_and_its_errors_pass():
    done = []

    def requeue(signum: int, frame: object) -> None:
        done.append(signum)
        sys.exit(-1)

    with pytest.raises(Terminated) as stop:
        stop_after(requeue)(signal.SIGUSR2, None)
    assert stop.value.signum == signal.SIGUSR2 and done == [signal.SIGUSR2]

    def out_of_timeouts(signum: int, frame: object) -> None:
        raise RuntimeError("Job not requeued because: timed-out too many times.")

    with pytest.raises(RuntimeError, match="timed-out too many times"):
        stop_after(out_of_timeouts)(signal.SIGUSR2, None)

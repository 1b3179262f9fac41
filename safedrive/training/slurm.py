"""Slurm job states for submitit on a cluster without job accounting.

submitit polls ``sacct`` for the state of the jobs it submitted. A cluster without accounting storage (a workstation's
single-node Slurm, ``AccountingStorageType=accounting_storage/none``) refuses every such call, and submitit warns
three lines per poll (``Bypassing sacct error ... status may be inaccurate``). :class:`ControllerWatcher` asks the
controller instead, ``scontrol show job --oneliner``, which knows every job still queued, running or finished in
the last ``MinJobAge`` seconds; on a cluster with accounting it is submitit's own watcher, unchanged.
:func:`use_controller_states` installs it for the jobs a sweep submits. This module needs submitit (the
``launchers`` extra); ``safedrive.train`` imports it where submitit is installed.

Examples:
    >>> line = "JobId=7 ArrayJobId=6 ArrayTaskId=1 JobName=x JobState=RUNNING Reason=None NodeList=vm Foo=a b"
    >>> states = controller_states(line + "\\nJobId=5 JobName=y JobState=COMPLETED NodeList=(null)")
    >>> states["6_1"]
    {'JobID': '6_1', 'State': 'RUNNING', 'NodeList': 'vm'}
    >>> states["5"]["State"]
    'COMPLETED'
"""

from __future__ import annotations

import re
import shutil
import subprocess
from functools import cache

from submitit.slurm.slurm import SlurmInfoWatcher, SlurmJob

from safedrive.training.preemption import job_fields


def controller_states(text: str) -> dict[str, dict[str, str]]:
    """``scontrol show job --oneliner`` as submitit's watcher keeps its states: by job id (``<array>_<task>`` for an
    array task), each with ``JobID``, ``State`` and ``NodeList``."""
    states = {}
    for line in text.splitlines():
        fields = job_fields(line)
        if "JobId" not in fields:
            continue
        task = fields.get("ArrayTaskId")
        job = f"{fields['ArrayJobId']}_{task}" if task and "ArrayJobId" in fields else fields["JobId"]
        states[job] = {"JobID": job, "State": fields.get("JobState", "UNKNOWN"), "NodeList": fields.get("NodeList", "")}
    return states


@cache
def accounting_disabled() -> bool:
    """Whether this cluster keeps no job accounting (``scontrol show config``); False where it cannot be asked."""
    if shutil.which("scontrol") is None:
        return False
    try:
        config = subprocess.run(["scontrol", "show", "config"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return False
    return bool(re.search(r"^AccountingStorageType\s*=\s*accounting_storage/none\s*$", config, re.MULTILINE))


class ControllerWatcher(SlurmInfoWatcher):
    """submitit's Slurm watcher, asking ``scontrol`` where the cluster keeps no accounting."""

    def _make_command(self) -> list[str] | None:
        command = super()._make_command()
        if command is None or not accounting_disabled():
            return command
        return ["scontrol", "show", "job", "--oneliner"]

    def read_info(self, string: bytes | str) -> dict[str, dict[str, str]]:
        text = string.decode() if isinstance(string, bytes) else string
        return controller_states(text) if accounting_disabled() else super().read_info(text)


def use_controller_states() -> None:
    """Makes submitit's Slurm jobs poll through :class:`ControllerWatcher`, with submitit's own delay."""
    if not isinstance(SlurmJob.watcher, ControllerWatcher):
        SlurmJob.watcher = ControllerWatcher(delay_s=SlurmJob.watcher._delay_s)

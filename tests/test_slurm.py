"""Sweeps on a real Slurm cluster: the single-node one of ``tests/slurm/start.sh`` (which ``.ci/run`` starts first).
Skipped, with the reason, where no cluster answers. The stand-ins of ``tests/fake_slurm/`` check the ``sbatch``
script that submitit writes (``tests/test_launchers.py``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest
from conftest import run_scalars

from safedrive.config.checkpoint import load_checkpoint


def idle_partition() -> str | None:
    """The name of a partition with an idle node, or None where no Slurm controller answers."""
    if shutil.which("sinfo") is None:
        return None
    try:
        out = subprocess.run(["sinfo", "-h", "-o", "%P %t"], capture_output=True, text=True, timeout=20).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    for line in out.splitlines():
        name, state = line.split()
        if state.startswith("idle"):
            return name.rstrip("*")
    return None


PARTITION = idle_partition()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        PARTITION is None, reason="no Slurm cluster with an idle node (start one: tests/slurm/start.sh)"
    ),
]


def test_a_two_job_sweep_runs_on_the_cluster_with_its_cpu_budget_and_no_accounting_noise(tmp_path):
    sweep = tmp_path / "sweep"
    command = [
        sys.executable,
        "-m",
        "safedrive.train",
        "-m",
        "hydra/launcher=slurm",
        f"hydra.launcher.partition={PARTITION}",
        "hydra.launcher.cpus_per_task=1",
        "hydra.launcher.mem_gb=2",
        "hydra.launcher.timeout_min=10",
        "seed=1,2",
        "ppo.total_frames=2048",
        "logger=csv",
        f"hydra.sweep.dir={sweep}",
    ]
    done = subprocess.run(
        command, capture_output=True, text=True, timeout=600, env={**os.environ, "WANDB_SILENT": "true"}
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Bypassing sacct error" not in done.stdout + done.stderr  # polled through scontrol, quietly
    runs = sorted(path for path in sweep.iterdir() if path.is_dir() and not path.name.startswith("."))
    assert [run.name for run in runs] == ["0_baseline_seed1", "1_baseline_seed2"]
    for run in runs:
        state = load_checkpoint(run / "checkpoint.pt")
        assert state["complete"] and state["frames"] == 2048
        assert "a budget of 1 CPUs per job" in (run / "train.log").read_text()  # from cpus_per_task
        assert sorted(run_scalars(run, "train/reward")) == list(range(1024, 2049, 1024))
    logs = list((sweep / ".submitit").glob("*/*_log.out"))
    assert len(logs) == 2  # each job ran as a Slurm array task of its own


def test_the_controller_reports_the_finished_jobs_states():
    from safedrive.training.slurm import ControllerWatcher, accounting_disabled, controller_states

    job = subprocess.run(
        ["sbatch", "--parsable", f"--partition={PARTITION}", "--wrap", "true"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert job.returncode == 0, job.stderr
    job_id = job.stdout.strip().split(";")[0]
    watcher = ControllerWatcher(delay_s=1)
    watcher.register_job(job_id)
    for _ in range(60):
        if watcher.is_done(job_id, mode="force"):
            break
        subprocess.run(["sleep", "1"], check=True)
    assert watcher.get_state(job_id, mode="cache") == "COMPLETED"
    if accounting_disabled():
        text = subprocess.run(["scontrol", "show", "job", "--oneliner"], capture_output=True, text=True).stdout
        assert controller_states(text)[job_id]["State"] == "COMPLETED"

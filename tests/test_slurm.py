"""Sweeps on a real Slurm cluster: the single-node one of ``tests/slurm/start.sh`` (which ``.ci/run`` starts first).
Skipped, with the reason, where no cluster answers. The stand-ins of ``tests/fake_slurm/`` check the ``sbatch``
script that submitit writes (``tests/test_launchers.py``)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest
from conftest import run_scalars

from safedrive.config.checkpoint import load_checkpoint
from safedrive.training.preemption import job_fields

LIVE = ("idle", "mix", "alloc", "comp")  # sinfo's short states of a node that runs jobs


def live_partition() -> str | None:
    """The name of a partition whose node takes jobs (idle, or busy with another's), the cluster's default first;
    None where no controller answers or every node is down or drained."""
    if shutil.which("sinfo") is None:
        return None
    try:
        out = subprocess.run(["sinfo", "-h", "-o", "%P %t"], capture_output=True, text=True, timeout=20).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    live = [name for name, state in (line.split() for line in out.splitlines()) if state.rstrip("*~#") in LIVE]
    return next((name.rstrip("*") for name in sorted(live, key=lambda name: not name.endswith("*"))), None)


def partitions() -> dict[str, dict[str, str]]:
    """``scontrol show partition``: each partition's fields, by name."""
    out = subprocess.run(["scontrol", "show", "partition", "--oneliner"], capture_output=True, text=True).stdout
    fields = [job_fields(line) for line in out.splitlines()]
    return {each["PartitionName"]: each for each in fields if "PartitionName" in each}


PARTITION = live_partition()
pytestmark = [
    pytest.mark.slow,
    pytest.mark.xdist_group("slurm"),  # one worker submits them one after another: the node has 2 CPUs
    pytest.mark.skipif(
        PARTITION is None, reason="no Slurm cluster with a node that takes jobs (start one: tests/slurm/start.sh)"
    ),
]


def sweep_command(sweep: Path, *overrides: str) -> list[str]:
    """A Slurm sweep of 1-CPU jobs on the cluster's default partition, logging to CSV, into ``sweep``."""
    launcher = [f"hydra.launcher.partition={PARTITION}", "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=2"]
    train = [sys.executable, "-m", "safedrive.train", "-m", "hydra/launcher=slurm", *launcher, "logger=csv"]
    return [*train, *overrides, f"hydra.sweep.dir={sweep}"]


def test_a_two_job_sweep_runs_on_the_cluster_with_its_cpu_budget_and_no_accounting_noise(tmp_path):
    sweep = tmp_path / "sweep"
    command = sweep_command(sweep, "hydra.launcher.timeout_min=10", "seed=1,2", "ppo.total_frames=2048")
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
        ["sbatch", "--parsable", f"--partition={PARTITION}", "--output=/dev/null", "--wrap", "true"],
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


def job_field(job_id: str, name: str) -> str:
    text = subprocess.run(["scontrol", "show", "job", "--oneliner", job_id], capture_output=True, text=True).stdout
    return job_fields(text).get(name, "")


def test_a_requeued_job_stops_with_one_line_and_resumes_to_every_frame_once(tmp_path):
    """``scontrol requeue`` on a running job: Slurm sends SIGCONT and SIGTERM to its steps (SIGKILL after KillWait).
    The job stops at a batch boundary with the one line of the stop handling (exit 143), Slurm runs it again, and it
    resumes from its checkpoint: the full frames, each CSV step once."""
    sweep, frames = tmp_path / "sweep", 16384
    command = sweep_command(sweep, "seed=1", f"ppo.total_frames={frames}", "progress=false")
    env = {**os.environ, "WANDB_SILENT": "true"}
    sweep_process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        run = sweep / "0_baseline_seed1"
        deadline = time.monotonic() + 300
        while not (run / "checkpoint.pt").is_file() and time.monotonic() < deadline:
            time.sleep(0.5)
        jobs = [path.name for path in (sweep / ".submitit").iterdir() if path.is_dir()]
        assert len(jobs) == 1, jobs
        job_id = jobs[0]
        subprocess.run(["scontrol", "requeue", job_id], check=True, timeout=30)
        while job_field(job_id, "JobState") != "PENDING" and time.monotonic() < deadline:
            time.sleep(0.5)  # requeued: pending until its BeginTime, about 2 min on
        subprocess.run(["scontrol", "update", f"jobid={job_id}", "StartTime=now"], timeout=30)  # no requeue delay
        assert sweep_process.wait(timeout=600) == 0
    finally:
        sweep_process.kill()
        for path in (sweep / ".submitit").glob("[0-9]*"):
            subprocess.run(["scancel", path.name], timeout=30)  # a finished job: a no-op
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["complete"] and state["frames"] == frames
    assert job_field(job_id, "Restarts") == "1" and job_field(job_id, "JobState") in ("COMPLETING", "COMPLETED")
    stops = [line for line in (run / "train.log").read_text().splitlines() if "stopped by SIGTERM" in line]
    logs = "".join(path.read_text() for path in (sweep / ".submitit" / job_id).glob("*_log.err"))
    assert len(stops) + logs.count("stopped by SIGTERM at ") >= 1, logs[-2000:]
    assert sorted(run_scalars(run, "train/reward")) == list(range(1024, frames + 1, 1024))  # each step once


def seconds_between(start: str, end: str) -> float:
    return (datetime.fromisoformat(end) - datetime.fromisoformat(start)).total_seconds()


def test_a_preempted_job_requeues_itself_and_resumes_to_every_frame_once(tmp_path):
    """A job of a higher ``PriorityTier`` partition needs the whole node: Slurm preempts the sweep's job
    (``PreemptMode=REQUEUE``, a ``GraceTime``) with SIGCONT and SIGTERM. The job stops with its one line and requeues
    itself (a job that exits in its grace time is otherwise marked FAILED), the preempting job starts well before the
    grace time is out, and the requeued job resumes from its checkpoint: the full frames, each CSV step once."""
    ours = partitions()[PARTITION]
    grace = int(ours.get("GraceTime", "0"))
    urgent = [
        name
        for name, fields in partitions().items()
        if int(fields.get("PriorityTier", "1")) > int(ours.get("PriorityTier", "1"))
    ]
    if ours.get("PreemptMode") != "REQUEUE" or grace == 0 or not urgent:
        pytest.skip(f"partition {PARTITION} is not preempted by requeue with a grace time (tests/slurm/start.sh's is)")
    cpus = subprocess.run(["sinfo", "-h", "-N", "-o", "%c", "-p", PARTITION], capture_output=True, text=True)
    sweep, frames = tmp_path / "sweep", 16384
    command = sweep_command(sweep, "seed=1", f"ppo.total_frames={frames}", "progress=false")
    sweep_process = subprocess.Popen(
        command, env={**os.environ, "WANDB_SILENT": "true"}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    run, job_id, preempting = sweep / "0_baseline_seed1", None, None
    try:
        deadline = time.monotonic() + 300
        while not (run / "checkpoint.pt").is_file() and time.monotonic() < deadline:
            time.sleep(0.5)
        (job_id,) = [path.name for path in (sweep / ".submitit").iterdir() if path.is_dir()]
        whole_node = ["sbatch", "--parsable", f"--partition={urgent[0]}", f"--cpus-per-task={cpus.stdout.split()[0]}"]
        wrap = ["--output=/dev/null", "--wrap", "sleep 1"]
        preempting = subprocess.run([*whole_node, *wrap], capture_output=True, text=True, check=True)
        preempting = preempting.stdout.strip().split(";")[0]
        while job_field(job_id, "JobState") not in ("PENDING", "FAILED") and time.monotonic() < deadline:
            time.sleep(0.5)  # requeued: pending until its BeginTime, about 2 min on; not requeued: FAILED
        subprocess.run(["scontrol", "update", f"jobid={job_id}", "StartTime=now"], timeout=30)  # no requeue delay
        assert sweep_process.wait(timeout=600) == 0, f"job {job_id}: {job_field(job_id, 'JobState')}"
    finally:
        sweep_process.kill()
        for job in (job_id, preempting):
            if job:
                subprocess.run(["scancel", job], timeout=30)  # a finished job: a no-op
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["complete"] and state["frames"] == frames
    assert job_field(job_id, "Restarts") == "1" and job_field(job_id, "JobState") in ("COMPLETING", "COMPLETED")
    logs = "".join(path.read_text() for path in (sweep / ".submitit" / job_id).glob("*_log.err"))
    requeued = re.findall(
        r"stopped by SIGTERM at (\d+) frames; the checkpoint of (\d+) frames is kept in .*; the Slurm job is requeued",
        logs,
    )
    assert len(requeued) == 1, logs[-2000:]
    assert requeued[0][0] == requeued[0][1]  # a checkpoint every batch: only the batch in flight is lost
    waited = seconds_between(job_field(preempting, "SubmitTime"), job_field(preempting, "StartTime"))
    assert waited < grace, f"the preempting job waited {waited} s: the grace time ran out"
    assert sorted(run_scalars(run, "train/reward")) == list(range(1024, frames + 1, 1024))  # each step once


def test_a_cancelled_sweep_leaves_each_jobs_last_checkpoint_loadable(tmp_path):
    """``scancel`` of every job of a running 2-job sweep, once each has a checkpoint: each job's checkpoint loads, an
    incomplete one, and a relaunch of the same sweep resumes both to their full frames."""
    sweep, frames = tmp_path / "sweep", 32768
    command = sweep_command(sweep, "seed=1,2", f"ppo.total_frames={frames}", "progress=false")
    env = {**os.environ, "WANDB_SILENT": "true"}
    runs = [sweep / "0_baseline_seed1", sweep / "1_baseline_seed2"]
    first = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not all((run / "checkpoint.pt").is_file() for run in runs) and time.monotonic() < deadline:
            time.sleep(0.5)
        jobs = [path.name for path in (sweep / ".submitit").iterdir() if path.is_dir()]
        subprocess.run(["scancel", *{job.split("_")[0] for job in jobs}], check=True, timeout=30)
        first.wait(timeout=300)
    finally:
        first.kill()
    for run in runs:
        state = load_checkpoint(run / "checkpoint.pt")
        assert not state["complete"] and 0 < state["frames"] < frames
    assert subprocess.run(command, env=env, capture_output=True, timeout=600).returncode == 0
    for run in runs:
        state = load_checkpoint(run / "checkpoint.pt")
        assert state["complete"] and state["frames"] == frames
        assert sorted(run_scalars(run, "train/reward")) == list(range(1024, frames + 1, 1024))


def test_a_job_past_its_time_limit_is_requeued_and_finishes_from_its_checkpoint(tmp_path):
    """``hydra.launcher.timeout_min=2`` with submitit's ``signal_delay_s=60``: Slurm sends USR2 about 60 s into the
    job, submitit's handler calls the launcher's checkpoint and requeues the job (``max_num_timeout`` allows 3), the job
    stops with its one line (saying so), and the requeued job resumes from the last checkpoint: the full frames, each
    CSV step once."""
    sweep, frames = tmp_path / "sweep", 131072
    limits = ["hydra.launcher.timeout_min=2", "hydra.launcher.signal_delay_s=60", "hydra.launcher.max_num_timeout=3"]
    command = sweep_command(sweep, "seed=1", f"ppo.total_frames={frames}", "progress=false", *limits)
    sweep_process = subprocess.Popen(
        command, env={**os.environ, "WANDB_SILENT": "true"}, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    run, job_id = sweep / "0_baseline_seed1", None
    try:
        deadline = time.monotonic() + 540
        while sweep_process.poll() is None and time.monotonic() < deadline:
            jobs = [path.name for path in (sweep / ".submitit").glob("[0-9]*") if path.is_dir()]
            job_id = jobs[0] if jobs else None
            if job_id and job_field(job_id, "JobState") == "PENDING" and job_field(job_id, "Restarts") not in ("", "0"):
                subprocess.run(["scontrol", "update", f"jobid={job_id}", "StartTime=now"], timeout=30)  # no delay
            time.sleep(2)
        assert sweep_process.wait(timeout=60) == 0
    finally:
        sweep_process.kill()
        if job_id:
            subprocess.run(["scancel", job_id], timeout=30)
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["complete"] and state["frames"] == frames
    assert int(job_field(job_id, "Restarts")) >= 1
    logs = "".join(path.read_text() for path in (sweep / ".submitit" / job_id).glob("*_log.*"))
    assert "this job is timed-out" in logs, logs[-2000:]  # submitit's own "Requeued job" line may die with the job
    assert re.search(r"stopped by SIGUSR2 at \d+ frames; .*; the Slurm job is requeued and resumes from it", logs)
    assert sorted(run_scalars(run, "train/reward")) == list(range(1024, frames + 1, 1024))  # each step once


def test_a_job_out_of_timeouts_ends_with_its_checkpoint_kept(tmp_path):
    """``max_num_timeout=0``: at the first USR2 submitit does not requeue the job ("timed-out too many times"), the
    sweep fails, and the job's last checkpoint loads, incomplete, for a later relaunch to resume."""
    sweep, frames = tmp_path / "sweep", 262144
    limits = ["hydra.launcher.timeout_min=2", "hydra.launcher.signal_delay_s=60", "hydra.launcher.max_num_timeout=0"]
    command = sweep_command(sweep, "seed=1", f"ppo.total_frames={frames}", "progress=false", *limits)
    done = subprocess.run(command, env={**os.environ, "WANDB_SILENT": "true"}, capture_output=True, timeout=400)
    assert done.returncode != 0
    (job,) = [path for path in (sweep / ".submitit").glob("[0-9]*") if path.is_dir()]
    logs = "".join(path.read_text() for path in job.glob("*_log.*"))
    assert "timed-out too many times" in logs and "Requeued job" not in logs, logs[-2000:]
    state = load_checkpoint(sweep / "0_baseline_seed1" / "checkpoint.pt")
    assert not state["complete"] and 0 < state["frames"] < frames

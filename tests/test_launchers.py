"""Sweeps on Hydra's launchers: joblib and submitit_local for real; Slurm through stand-ins for its commands."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import TINY_ENVPOOL

from safedrive.config.checkpoint import load_checkpoint
from safedrive.envs.backends.envpool import EnvPoolBackend
from safedrive.envs.backends.gym import GymBackend
from safedrive.training.resources import cpu_budget

TINY = ["variant=baseline,hard", *TINY_ENVPOOL, "logger=csv"]
CPUS = len(os.sched_getaffinity(0))
FAKE_SLURM = Path(__file__).resolve().parent / "fake_slurm"


def sweep(tmp_path: Path, *launcher: str, env: dict | None = None) -> Path:
    out = tmp_path / "sweep"
    command = [sys.executable, "-m", "safedrive.train", "-m", *launcher, *TINY, f"hydra.sweep.dir={out}"]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    return out


def assert_two_runs(out: Path, budget: int) -> None:
    runs = sorted(p for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert [p.name for p in runs] == ["0_baseline_seed42", "1_hard_seed42"]
    for run in runs:
        state = load_checkpoint(run / "checkpoint.pt")
        assert state["frames"] == 128 and state["complete"]
        assert state["config"]["variant"]["name"] == run.name.split("_")[1]
        assert (run / "csv" / "scalars" / "frames.csv").read_text().split() == ["64,64.0", "128,128.0"]
        threads = min(2, budget)  # envpool's 2 threads, capped at the job's CPUs
        assert f"threads: torch 1, env {threads} (a budget of {budget} CPUs per job)" in (run / "train.log").read_text()


@pytest.mark.slow
def test_joblib_runs_the_jobs_in_parallel_processes(tmp_path):
    out = sweep(tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert_two_runs(out, budget=max(1, CPUS // 2))


@pytest.mark.slow
def test_submitit_local_runs_the_same_code_path(tmp_path):
    out = sweep(
        tmp_path, "hydra/launcher=submitit_local", "hydra.launcher.cpus_per_task=1", "hydra.launcher.timeout_min=10"
    )
    assert_two_runs(out, budget=1)
    assert any((out / ".submitit").rglob("*_result.pkl"))  # submitit's own record of each finished job


@pytest.mark.slow
def test_the_slurm_launcher_submits_an_array_with_its_settings(tmp_path):
    """Slurm cannot run here: ``tests/fake_slurm`` stands in for sbatch, srun, sacct and scancel, and runs each
    array task at once on this machine. Everything above them is real: Hydra's submitit launcher, submitit's
    sbatch script and job pickles, and the jobs themselves."""
    state = tmp_path / "slurm_state"
    state.mkdir()
    env = {**os.environ, "FAKE_SLURM_DIR": str(state), "PATH": f"{FAKE_SLURM}{os.pathsep}{os.environ['PATH']}"}
    out = sweep(tmp_path, "hydra/launcher=slurm", "hydra.launcher.partition=test", env=env)
    assert_two_runs(out, budget=2)  # cpus_per_task
    [script] = state.glob("submitted_*.sh")
    flags = set(re.findall(r"^#SBATCH (\S+)$", script.read_text(), re.MULTILINE))
    assert {"--partition=test", "--cpus-per-task=2", "--time=30", "--mem=8GB", "--array=0-1%2"} <= flags


@pytest.mark.slow
def test_the_slurm_settings_compose(tmp_path):
    command = [sys.executable, "-m", "safedrive.train", "hydra/launcher=slurm", "hydra.launcher.account=lab"]
    result = subprocess.run([*command, "--cfg", "hydra"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    launcher = yaml.safe_load(result.stdout)["hydra"]["launcher"]
    assert launcher["_target_"].endswith("submitit_launcher.SlurmLauncher")
    assert (launcher["account"], launcher["partition"], launcher["max_num_timeout"]) == ("lab", None, 3)


@pytest.mark.parametrize(
    "launcher, cpus, budget",
    [
        (None, 16, 16),
        ({"_target_": "hydra._internal.core_plugins.basic_launcher.BasicLauncher"}, 16, 16),
        ({"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "n_jobs": 4}, 16, 4),
        ({"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "n_jobs": -1}, 16, 1),
        ({"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "n_jobs": -2}, 16, 1),
        ({"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "n_jobs": 32}, 16, 1),
        (
            {"_target_": "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher", "cpus_per_task": 3},
            16,
            3,
        ),
        (
            {
                "_target_": "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher",
                "cpus_per_task": None,
            },
            16,
            1,
        ),
    ],
)
def test_cpu_budget_by_hand(launcher, cpus, budget):
    assert cpu_budget(launcher, cpus) == budget


def test_thread_caps():
    envpool = EnvPoolBackend(name="envpool", num_envs=64, num_threads=2)
    assert envpool.capped(1) == EnvPoolBackend(name="envpool", num_envs=64, num_threads=1)
    assert envpool.capped(4) == envpool and envpool.capped(1).env_threads == 1
    gym = GymBackend(name="gym", num_workers=2)
    assert gym.capped(1) == gym

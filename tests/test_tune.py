"""The tuning study: a real Optuna study in SQLite, each trial a real training run, resumed by a relaunch."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import ClassVar

import pytest

from safedrive import tune
from safedrive.config.checkpoint import load_checkpoint

TINY = [
    "backend.num_envs=4",
    "env.config.duration=20",
    "ppo.total_frames=256",
    "ppo.frames_per_batch=256",
    "ppo.minibatch_size=64",
    "ppo.num_epochs=2",
    "final_eval.episodes=4",
    "final_eval.num_envs=2",
    "logger=csv",
]
SPACE = ["ppo.lr", "ppo.gamma", "ppo.num_epochs", "ppo.minibatch_size", "ppo.entropy_coeff"]


def train_list(words: list[str]) -> str:
    return "study.train=[" + ",".join(f"'{word}'" for word in words) + "]"


def study_args(path: Path, trials: int, *more: str, train: list[str] = TINY) -> list[str]:
    # the driver study's space, less its model keys: a tiny budget at the edges of every distribution
    return [f"study.dir={path}", f"study.n_trials={trials}", train_list(train), "~study.space.model", *more]


def db_trials(path: Path) -> list[tuple[int, str, list[float]]]:
    """(number, state, values) of every trial, read from the SQLite file with no Optuna in between."""
    with sqlite3.connect(path / "study.db") as db:
        rows = db.execute("SELECT trial_id, number, state FROM trials ORDER BY number").fetchall()
        values = db.execute("SELECT trial_id, objective, value FROM trial_values ORDER BY objective").fetchall()
    return [(number, state, [v for t, _, v in values if t == trial]) for trial, number, state in rows]


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory) -> tuple[Path, str]:
    path = tmp_path_factory.mktemp("study") / "tiny"
    args = study_args(path, 3, "study.n_jobs=2")  # two trials side by side, one CPU each
    process = subprocess.run(
        [sys.executable, "-m", "safedrive.tune", *args], capture_output=True, text=True, timeout=900
    )
    assert process.returncode == 0, process.stderr[-2000:]
    return path, process.stdout


@pytest.mark.slow
def test_three_trials_are_three_runs_whose_evaluations_are_the_studys_values(tiny_study):
    path, out = tiny_study
    trials = db_trials(path)
    assert [(number, state) for number, state, _ in trials] == [(0, "COMPLETE"), (1, "COMPLETE"), (2, "COMPLETE")]
    for number, _, values in trials:
        run = path / "trials" / f"trial_{number:03d}"
        metrics = json.loads((run / "eval_final.json").read_text())["metrics"]
        assert values == [metrics["env_return"]["mean"], metrics["collisions_per_100km"]["mean"]]
        assert load_checkpoint(run / "checkpoint.pt")["complete"]
    lines = [line for line in out.splitlines() if line.startswith("[")]
    assert [line.split("]")[0] for line in lines] == ["[1/3", "[2/3", "[3/3"]
    assert all(f"{key}=" in lines[0] for key in SPACE) and "Pareto front: trials [" in lines[0]
    assert "python -m safedrive.train -m " in out and (path / "pareto.png").stat().st_size > 0
    assert "| trial | state | ppo.lr |" in (path / "pareto.md").read_text()


@pytest.mark.slow
def test_relaunching_a_finished_study_runs_no_trial_again(tiny_study, capsys):
    path, _ = tiny_study
    stamps = {p: p.stat().st_mtime_ns for p in (path / "trials").glob("*/checkpoint.pt")}
    tune.main(study_args(path, 3))
    assert (
        "3 of 3 trials finished, 0 interrupted (resumed from their checkpoints), 0 to start" in capsys.readouterr().out
    )
    assert {p: p.stat().st_mtime_ns for p in (path / "trials").glob("*/checkpoint.pt")} == stamps
    assert len(db_trials(path)) == 3


@pytest.mark.slow
def test_a_trial_killed_with_its_study_resumes_from_its_checkpoint(tmp_path):
    path = tmp_path / "killed"
    longer = [word for word in TINY if not word.startswith("ppo.total_frames")] + ["ppo.total_frames=5120"]
    command = [sys.executable, "-m", "safedrive.tune", *study_args(path, 1, train=longer)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    checkpoint, deadline = path / "trials" / "trial_000" / "checkpoint.pt", time.monotonic() + 600
    try:
        while not checkpoint.is_file():
            assert process.poll() is None and time.monotonic() < deadline, "the study ended before it could be killed"
            time.sleep(0.1)
    finally:
        os.killpg(process.pid, signal.SIGKILL)  # the study and its trial, as a lost machine or a Slurm kill would
        process.wait(timeout=300)
    kept = load_checkpoint(checkpoint)["frames"]
    assert db_trials(path)[0][1] == "RUNNING" and 0 < kept < 5120

    tune.main(study_args(path, 1, train=longer))
    ((number, state, values),) = db_trials(path)
    assert (number, state, len(values)) == (0, "COMPLETE", 2)
    assert f"resuming {checkpoint.parent} from {kept} frames" in (checkpoint.parent / "train.log").read_text()
    assert load_checkpoint(checkpoint)["frames"] == 5120


@pytest.mark.parametrize(
    "override, message",
    [
        ("+study.space.ppo.lrr={type: float, low: 0.1, high: 0.2}", "study.space.ppo.lrr: ppo.lrr is not a known key"),
        ("study.space.ppo.gamma.high=0.5", "study.space.ppo.gamma.high=0.5 is not allowed; study.space.ppo.gamma.h"),
        ("study.space.ppo.num_epochs.type=float", "study.space.ppo.num_epochs: ppo.num_epochs='4.0' is not allowed"),
        ("study.space.ppo.gamma.high=1.5", "study.space.ppo.gamma: ppo.gamma=1.5 is not allowed; ppo.gamma must be"),
        ("study.space.ppo.lr.low=0", "study.space.ppo.lr.low=0 is not allowed; study.space.ppo.lr.low must be > 0 wi"),
        ("study.space.ppo.minibatch_size.choices=[]", "study.space.ppo.minibatch_size.choices=[] is not allowed"),
        ("study.objectives=[env_return,speed]", "study.objectives[1]='speed' is not allowed; study.objectives[1] m"),
        ("study.directions=[maximize]", "study.directions=['maximize'] is not allowed; study.directions must be 2 "),
        ("study.n_trials=0", "study.n_trials=0 is not allowed; study.n_trials must be >= 1"),
        ("study.sampler._target_=optuna.samplers.Nope", "study.sampler._target_='optuna.samplers.Nope' is not allo"),
        ("study=nope", "study='nope' is not a known study; allowed: driver"),
    ],
)
def test_bad_input_is_one_line_before_any_trial(tmp_path, capsys, override, message):
    path = tmp_path / "bad"
    with pytest.raises(SystemExit) as stop:
        tune.main([*study_args(path, 1), override])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and err.startswith(f"error: {message}") and err.count("\n") == 1, err
    assert not (path / "study.db").exists()


def test_an_objective_that_no_evaluation_writes_is_refused(tmp_path, capsys):
    without = [word for word in TINY if not word.startswith("final_eval.episodes")]
    with pytest.raises(SystemExit):
        tune.main(study_args(tmp_path / "s", 1, train=[*without, "final_eval.episodes=0"]))
    assert capsys.readouterr().err == (
        "error: final_eval.episodes=0 is not allowed; final_eval.episodes must be > 0 in study.train: "
        "the trials' objectives come from it\n"
    )


class InProcessTrial:
    """Stands in for the study's ``subprocess.Popen`` of a trial: runs the trial's ``safedrive.train`` command in this
    process (its overrides, the real trainer and its final evaluation), so that the quick loop checks the tune path
    without starting a process. With ``stops``, the first trials stop after their first checkpoint, as the study's
    SIGTERM would stop them, and exit with the trainer's code for it."""

    stops = 0
    commands: ClassVar[list[list[str]]] = []

    def __init__(self, command: list[str], **_: object) -> None:
        from conftest import compose_cfg

        from safedrive.analysis.evaluation import final_objectives
        from safedrive.common.errors import Stopped, Terminated
        from safedrive.training import recorder, trainer

        InProcessTrial.commands.append(command)
        assert command[1:3] == ["-m", "safedrive.train"]
        words = command[3:]
        run_dir = Path(next(word.split("=", 1)[1] for word in words if word.startswith("hydra.run.dir=")))
        cfg = compose_cfg(*[word for word in words if not word.startswith("hydra.")])
        real_record = recorder.Recorder.record

        def record(self: recorder.Recorder, frames: int, metrics: dict) -> None:
            real_record(self, frames, metrics)
            if InProcessTrial.stops and self.saved:
                InProcessTrial.stops -= 1
                raise Terminated(signal.SIGTERM)

        recorder.Recorder.record = record
        try:
            trainer.train(cfg, run_dir)
            final_objectives(cfg, run_dir, load_checkpoint(run_dir / "checkpoint.pt"))
            self.code = 0
        except Stopped as stop:
            self.code = stop.exit_code
        finally:
            recorder.Recorder.record = real_record

    def wait(self) -> int:
        return self.code


def test_a_stopped_trial_stays_running_and_the_relaunch_resumes_it_in_process(tmp_path, monkeypatch, capsys):
    """The quick loop's check of the tune path: trials run in this process (``InProcessTrial``)."""
    from safedrive.tuning import study

    monkeypatch.setattr(study.subprocess, "Popen", InProcessTrial)
    monkeypatch.setattr(InProcessTrial, "stops", 1)
    monkeypatch.setattr(InProcessTrial, "commands", [])
    path = tmp_path / "study"
    two_batches = [word for word in TINY if not word.startswith("ppo.total_frames")] + ["ppo.total_frames=512"]
    tune.main(study_args(path, 1, "study.n_jobs=1", train=two_batches))
    checkpoint = path / "trials" / "trial_000" / "checkpoint.pt"
    assert db_trials(path) == [(0, "RUNNING", [])] and load_checkpoint(checkpoint)["frames"] == 256
    assert (
        "0 of 1 trials finished, 0 interrupted (resumed from their checkpoints), 1 to start; 1 at once"
        in capsys.readouterr().out
    )

    tune.main(study_args(path, 1, "study.n_jobs=1", train=two_batches))
    assert (
        "0 of 1 trials finished, 1 interrupted (resumed from their checkpoints), 0 to start; 1 at once"
        in capsys.readouterr().out
    )
    ((number, state, values),) = db_trials(path)
    metrics = json.loads((checkpoint.parent / "eval_final.json").read_text())["metrics"]
    assert (number, state) == (0, "COMPLETE") and values == [
        metrics["env_return"]["mean"],
        metrics["collisions_per_100km"]["mean"],
    ]
    assert load_checkpoint(checkpoint)["frames"] == 512
    first, again = InProcessTrial.commands
    assert first == again  # the interrupted trial's own values, into its own directory


def test_a_relaunched_study_repeats_no_trial(tmp_path, monkeypatch):
    """One trial, then a relaunch to three (trials in process): the relaunch's sampler continues, so no two trials
    share their values (a sampler seeded as at the first launch would draw trial 0's again)."""
    from safedrive.tuning import study

    monkeypatch.setattr(study.subprocess, "Popen", InProcessTrial)
    monkeypatch.setattr(InProcessTrial, "commands", [])
    path = tmp_path / "study"
    tune.main(study_args(path, 1, "study.n_jobs=1"))  # in process: one trial at a time
    tune.main(study_args(path, 3, "study.n_jobs=1"))
    storage = f"sqlite:///{path / 'study.db'}"
    params = [trial.params for trial in study.optuna.load_study(study_name="driver", storage=storage).trials]
    assert len(params) == 3 and all(params[i] != params[j] for i in range(3) for j in range(i)), params
    assert [state for _, state, _ in db_trials(path)] == ["COMPLETE"] * 3

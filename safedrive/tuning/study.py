"""Running a study: Optuna asks for a trial, the trial trains and evaluates as an ordinary run, Optuna is told.

The study lives in Optuna's RDB storage, a SQLite file in the study's directory, so relaunching the same command
resumes it: complete trials are not run again, and a trial that a kill left running (its process gone) is resumed
from its checkpoint, in its own run directory, and told when it completes. Trials run in ``n_jobs`` processes side
by side, each capped at its share of the CPUs.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from safedrive.common.metric_names import FINAL_EVAL
from safedrive.config.resume import run_lock
from safedrive.config.variants import build
from safedrive.tuning.space import text
from safedrive.tuning.spec import StudySpec, check_trials, retrain_command

optuna.logging.set_verbosity(optuna.logging.WARNING)
STOPPED = (130, 143, -2, -9, -15)  # Ctrl-C, SIGTERM (the trainer's own exit codes), or killed by those signals


@dataclass
class Outcome:
    number: int
    params: dict[str, Any]
    values: list[float] | None  # None: the trial failed
    seconds: float
    note: str = ""


def trial_dir(spec: StudySpec, number: int) -> Path:
    return spec.path / "trials" / f"trial_{number:03d}"


def continued(sampler: dict[str, Any], trials: int) -> dict[str, Any]:
    """The sampler node of a study relaunched with ``trials`` trials in its storage: its ``seed`` moved on by them,
    so that the relaunch draws new values (a sampler's random start, and its random fallbacks, replay its seed) and
    the same storage always gives the same sampler. A node without a seed is left as it is.

    Examples:
        >>> continued({"_target_": "optuna.samplers.TPESampler", "seed": 0}, 3)
        {'_target_': 'optuna.samplers.TPESampler', 'seed': 3}
        >>> continued({"_target_": "optuna.samplers.RandomSampler", "seed": None}, 3)["seed"] is None
        True
    """
    if sampler.get("seed") is None:
        return sampler
    return {**sampler, "seed": int(sampler["seed"]) + trials}


class Study:
    """One study: its spec, its Optuna study in SQLite, and the trials it still has to run."""

    def __init__(self, spec: StudySpec) -> None:
        self.spec = spec
        self.resources = check_trials(spec)  # every bad input is one line before the storage is touched
        spec.path.mkdir(parents=True, exist_ok=True)
        self.optuna = optuna.create_study(
            storage=spec.storage,
            study_name=spec.name,
            directions=spec.directions,
            sampler=build(spec.sampler, "study.sampler"),
            load_if_exists=True,
        )
        if self.optuna.trials:  # a relaunch: a sampler seeded as at the first launch would draw its trials again
            self.optuna.sampler = build(continued(spec.sampler, len(self.optuna.trials)), "study.sampler")
        self.lock = threading.Lock()
        self.processes: set[subprocess.Popen] = set()
        self.stopping = False
        self.started = time.monotonic()
        self.done_here = self.finished_before = 0

    def run(self, say: Any = print) -> None:
        """Runs trials until ``n_trials`` have finished (complete or failed), resuming interrupted ones first."""
        with run_lock(self.spec.path):
            interrupted = [t.number for t in self.optuna.get_trials(states=(TrialState.RUNNING,))]
            self.finished_before = self.finished()
            todo = max(0, self.spec.n_trials - self.finished_before - len(interrupted))
            say(self.opening(len(interrupted), todo))
            jobs: list[int | None] = [*interrupted, *[None] * todo]  # a trial number to resume, or a new trial
            with ThreadPoolExecutor(max_workers=self.spec.n_jobs) as pool:
                try:
                    for outcome in pool.map(self.run_trial, jobs):
                        self.done_here += 1
                        if outcome.note != "stopped":
                            say(self.progress(outcome, len(jobs)))
                except BaseException:  # Ctrl-C or SIGTERM: the trials stop at their checkpoints, then the study
                    self.stop()
                    raise

    def stop(self) -> None:
        """Stops the running trials as a SIGTERM does (each keeps its checkpoint), and no new one starts."""
        with self.lock:
            self.stopping = True
            for process in self.processes:
                process.terminate()

    def finished(self) -> int:
        return len(self.optuna.get_trials(states=(TrialState.COMPLETE, TrialState.FAIL)))

    def opening(self, interrupted: int, todo: int) -> str:
        return (
            f"study {self.spec.name} in {self.spec.path}: "
            f"{self.finished_before} of {self.spec.n_trials} trials finished, "
            f"{interrupted} interrupted (resumed from their checkpoints), {todo} to start; {self.spec.n_jobs} at once"
        )

    def ask(self, number: int | None) -> tuple[int, dict[str, Any]]:
        """A new trial's number and values, or an interrupted trial's own."""
        with self.lock:
            if number is not None:
                return number, dict(self.optuna.trials[number].params)
            trial = self.optuna.ask(self.spec.distributions)
            return trial.number, dict(trial.params)

    def run_trial(self, number: int | None) -> Outcome:
        if self.stopping:
            return Outcome(-1, {}, None, 0.0, "stopped")
        number, params = self.ask(number)
        run_dir, start = trial_dir(self.spec, number), time.monotonic()
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "safedrive.train", *self.spec.trial_overrides(params), *self.resources]
        command += ["progress=false", f"hydra.run.dir={run_dir}"]
        with run_dir.with_suffix(".log").open("a") as log:
            process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
            with self.lock:
                self.processes.add(process)
            code = process.wait()
            with self.lock:
                self.processes.discard(process)
        if code in STOPPED:  # stopped with the study: it stays running in the storage, and resumes next time
            return Outcome(number, params, None, time.monotonic() - start, "stopped")
        values, note = None, f"exit code {code}, see {run_dir.with_suffix('.log')}"
        if code == 0:
            result = json.loads((run_dir / FINAL_EVAL).read_text())
            values, note = [result["metrics"][name]["mean"] for name in self.spec.objectives], ""
        with self.lock:
            if values is None:
                self.optuna.tell(number, state=TrialState.FAIL)
            else:
                self.optuna.tell(number, values)
        return Outcome(number, params, values, time.monotonic() - start, note)

    def progress(self, outcome: Outcome, total: int) -> str:
        """One line per finished trial: its values, its objectives, the Pareto front so far, and an ETA."""
        params = " ".join(f"{key}={_short(value)}" for key, value in outcome.params.items())
        if outcome.values is None:
            got = f"failed ({outcome.note})"
        else:
            got = ", ".join(
                f"{name} {value:.3g}" for name, value in zip(self.spec.objectives, outcome.values, strict=True)
            )
        with self.lock:
            front = sorted(t.number for t in self.optuna.best_trials)
        left = total - self.done_here
        eta = (time.monotonic() - self.started) / self.done_here * left
        return (
            f"[{self.finished_before + self.done_here}/{self.spec.n_trials}] "
            f"trial {outcome.number} ({outcome.seconds / 60:.1f} min): "
            f"{params} -> {got}; Pareto front: trials {front}; ETA {_duration(eta)}"
        )


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else text(value)


def _duration(seconds: float) -> str:
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"


def trials_table(spec: StudySpec, trials: Sequence[optuna.trial.FrozenTrial]) -> list[str]:
    """Trials as markdown rows: number, state, values and objectives."""
    keys = list(spec.distributions)
    named = zip(spec.objectives, spec.directions, strict=True)
    head = ["trial", "state", *keys, *(f"{name} ({direction})" for name, direction in named)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for trial in sorted(trials, key=lambda trial: trial.number):
        values = [f"{v:.3g}" for v in trial.values or []] or ["-"] * len(spec.objectives)
        params = [_short(trial.params[key]) if key in trial.params else "-" for key in keys]
        lines.append("| " + " | ".join([str(trial.number), trial.state.name.lower(), *params, *values]) + " |")
    return lines


def front_table(spec: StudySpec, study: optuna.Study) -> str:
    """The Pareto front (the best trial, for one objective) as a markdown table, with each trial's retrain command."""
    best = sorted(study.best_trials, key=lambda trial: trial.number)
    lines = trials_table(spec, best)
    lines += ["", "Retrain a trial's config with more seeds:", ""]
    lines += [f"- trial {t.number}: `{retrain_command(spec, t.params, t.number, range(1, 6))}`" for t in best]
    return "\n".join(lines)


def front_figure(spec: StudySpec, study: optuna.Study, path: Path) -> Path:
    """Optuna's Pareto-front plot (two or three objectives), or its optimisation history (one), as a PNG."""
    import warnings

    import matplotlib

    matplotlib.use("Agg")
    from optuna.visualization import matplotlib as plots

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the plots are marked experimental
        if len(spec.objectives) in (2, 3):
            axes = plots.plot_pareto_front(study, target_names=spec.objectives)
        else:
            axes = plots.plot_optimization_history(study, target_name=spec.objectives[0])
    axes.figure.savefig(path, dpi=120, bbox_inches="tight")
    matplotlib.pyplot.close(axes.figure)
    return path

"""Errors that safedrive reports to the user as one line."""

import argparse
import signal


class ConfigError(ValueError):
    """A config value that is not allowed. The message is one line naming the key."""


class NonFiniteError(RuntimeError):
    """A NaN or inf in the loss or the parameters: the run stops, its last good checkpoint untouched."""


class Stopped(Exception):
    """A run stopped by a signal (Ctrl-C, or a SIGTERM such as a Slurm preemption), its checkpoint kept.

    Examples:
        >>> stop = Stopped(signal.SIGTERM, 3072, 2048, "outputs/runs/a")
        >>> stop.exit_code
        143
        >>> print(stop)  # doctest: +NORMALIZE_WHITESPACE
        stopped by SIGTERM at 3072 frames; the checkpoint of 2048 frames is kept in outputs/runs/a;
        resume: python -m safedrive.train resume=outputs/runs/a
        >>> print(stop.requeued())  # doctest: +NORMALIZE_WHITESPACE
        stopped by SIGTERM at 3072 frames; the checkpoint of 2048 frames is kept in outputs/runs/a;
        the Slurm job is requeued and resumes from it
    """

    def __init__(self, signum: int, reached: int, kept: int, run_dir: object) -> None:
        name = signal.Signals(signum).name
        checkpoint = f"the checkpoint of {kept} frames is kept" if kept else "no checkpoint was written yet"
        self.stop = f"stopped by {name} at {reached} frames; {checkpoint} in {run_dir}"
        super().__init__(f"{self.stop}; resume: python -m safedrive.train resume={run_dir}")
        self.signum, self.kept = int(signum), kept
        self.exit_code = 128 + int(signum)  # the shell's convention: 130 for SIGINT, 143 for SIGTERM

    def requeued(self) -> str:
        """The line for a Slurm job that is requeued (by itself at a preemption, or by submitit): Slurm resumes it."""
        return f"{self.stop}; the Slurm job is requeued and {'resumes from it' if self.kept else 'starts again'}"


class Terminated(BaseException):
    """Raised in the training process by its SIGTERM handler (a BaseException, as KeyboardInterrupt is, so that no
    ``except Exception`` on the way swallows it)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, ``error: ...``, with exit code 2 (no usage block)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"error: {message}\n")

"""Train a PPO agent (baseline, soft, hard, ...) on highway-env.

    python -m safedrive.train                                   # the paper's PPO-Baseline, seed 42
    python -m safedrive.train variant=soft,hard -m              # a Hydra sweep over variants
    python -m safedrive.train -m variant=baseline,soft,hard seed=1,2,3

The command line is checked first (every job of a sweep, before any starts, in well under a second: torch
and TorchRL are not loaded yet); then Hydra runs each job: :func:`safedrive.training.trainer.train`.

A finished job ends with one line: its run directory, its final env return and the command that evaluates it.
Ctrl-C or SIGTERM (a Slurm preemption) stops a job with one line: the frames reached, the checkpoint kept and the
command that resumes it; the exit code is 130 or 143. A Slurm job being preempted requeues itself first, and one
at its time limit is requeued by submitit (USR2, exit 140): the line then says so
(:mod:`safedrive.training.preemption`). A bad config exits with 2, a NaN in training with 3.
"""

from __future__ import annotations

import importlib.util
import signal
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from safedrive.common.errors import ConfigError, NonFiniteError, Stopped, Terminated
from safedrive.config.cli import check_command_line
from safedrive.config.resume import resume_config, run_lock
from safedrive.training.preemption import requeue_if_preempted, stop_after
from safedrive.training.resources import cpu_budget

if importlib.util.find_spec("submitit") is not None:  # the Slurm launcher's polls, quiet without job accounting
    from safedrive.training.slurm import use_controller_states

    use_controller_states()


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> list[float] | None:
    """One job; returns the final evaluation's ``tune.objectives`` (None without ``final_eval.episodes``), which
    Hydra hands to a sweeper as the job's return value."""
    hydra_cfg = HydraConfig.get()
    run_dir = Path(cfg.resume) if cfg.resume is not None else Path(hydra_cfg.runtime.output_dir)
    previous = signal.signal(signal.SIGTERM, _terminate)  # a Slurm preemption stops the run as Ctrl-C does
    submitit_usr2 = signal.getsignal(signal.SIGUSR2)  # submitit's: checkpoint and requeue at the time limit
    if callable(submitit_usr2):
        signal.signal(signal.SIGUSR2, stop_after(submitit_usr2))
    try:
        if cfg.resume is not None:
            cfg = resume_config(cfg, run_dir)
        with run_lock(run_dir):
            from safedrive.analysis.evaluation import closing_line, final_objectives
            from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint
            from safedrive.training import trainer  # torch and TorchRL load here, once the config is checked

            trainer.train(cfg, run_dir, cpu_budget(OmegaConf.to_container(hydra_cfg.launcher, resolve=True)))
            state = load_checkpoint(run_dir / CHECKPOINT)  # read once, for both
            objectives = final_objectives(cfg, run_dir, state)
            print(closing_line(run_dir, state))
            return objectives
    except (ConfigError, NonFiniteError) as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2 if isinstance(error, ConfigError) else 3)
    except Stopped as stop:
        print(stop.requeued() if _requeued(stop.signum) else stop, file=sys.stderr)
        sys.exit(stop.exit_code)
    except (KeyboardInterrupt, Terminated) as stop:  # before training started: nothing to keep
        signum = getattr(stop, "signum", signal.SIGINT)
        requeued = "; the Slurm job is requeued and starts again" if _requeued(signum) else ""
        print(f"stopped by {signal.Signals(signum).name} before training started{requeued}", file=sys.stderr)
        sys.exit(128 + signum)
    finally:
        signal.signal(signal.SIGTERM, previous)
        if callable(submitit_usr2):
            signal.signal(signal.SIGUSR2, submitit_usr2)


def _terminate(signum: int, frame: object) -> None:
    raise Terminated(signum)


def _requeued(signum: int) -> bool:
    """Whether the stopped job is requeued: by submitit (its USR2 handler), or by itself where Slurm preempts it."""
    return signum == signal.SIGUSR2 or (signum == signal.SIGTERM and requeue_if_preempted())


def cli() -> None:
    """Checks every job's config (one line on the first bad one), then hands over to Hydra."""
    try:
        check_command_line(sys.argv[1:])
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    main()


if __name__ == "__main__":
    cli()

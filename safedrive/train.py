"""Train a PPO agent (baseline, soft, hard, ...) on highway-env.

    python -m safedrive.train                                   # the paper's PPO-Baseline, seed 42
    python -m safedrive.train variant=soft,hard -m              # a Hydra sweep over variants
    python -m safedrive.train -m variant=baseline,soft,hard seed=1,2,3

The command line is checked first (every job of a sweep, before any starts, in well under a second: torch
and TorchRL are not loaded yet); then Hydra runs each job: :func:`safedrive.training.trainer.train`.
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from safedrive.config.cli import check_command_line
from safedrive.config.errors import ConfigError, NonFiniteError
from safedrive.config.resume import resume_config, run_lock
from safedrive.training.resources import cpu_budget


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(cfg.resume) if cfg.resume is not None else Path(hydra_cfg.runtime.output_dir)
    try:
        if cfg.resume is not None:
            cfg = resume_config(cfg, run_dir)
        with run_lock(run_dir):
            from safedrive.training.trainer import train  # torch and TorchRL load here, once the config is checked

            train(cfg, run_dir, cpu_budget(OmegaConf.to_container(hydra_cfg.launcher, resolve=True)))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(3)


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

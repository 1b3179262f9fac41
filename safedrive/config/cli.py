"""The command line, checked before any job starts: every job of a sweep is composed and checked.

Hydra's own argument parser reads the command line and Hydra's own override parser expands the
sweep (``a=1,2 b=x,y``: the product, as Hydra's basic sweeper does); each job is composed with
Hydra's compose API, its Hydra settings (``hydra/launcher=...``) included, and checked by the schema
(:func:`safedrive.config.schema.check_config`). The first bad job stops the command with one line.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.utils import get_args_parser
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf, open_dict

from safedrive.config import schema
from safedrive.config.errors import ConfigError
from safedrive.config.resume import check_free, check_resume
from safedrive.config.variants import CONF_DIR

schema.register()
OmegaConf.register_new_resolver("safedrive.run_dir", lambda resume, default: resume or default, replace=True)
OmegaConf.register_new_resolver(
    "safedrive.output_subdir", lambda resume: ".hydra_resume" if resume else ".hydra", replace=True
)


def parse_overrides(overrides: Sequence[str]) -> list[Override]:
    try:
        return OverridesParser.create().parse_overrides(list(overrides))
    except Exception as error:
        raise ConfigError(schema.describe_error(error)) from None


def sweep_jobs(overrides: Sequence[Override]) -> list[list[str]]:
    """Each job's overrides: the product of the sweep overrides' values, in command-line order."""
    choices = []
    for override in overrides:
        if override.is_sweep_override():
            key = override.get_key_element()
            choices.append([f"{key}={value}" for value in override.sweep_string_iterator()])
        else:
            choices.append([override.input_line])
    return [list(job) for job in itertools.product(*choices)]


def compose_job(overrides: list[str]) -> tuple[DictConfig, Path]:
    """The job's config and its run directory (a single run's); its Hydra settings (the launcher and its
    keys) are composed and checked with it."""
    try:
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
        run_dir = Path(str(cfg.hydra.run.dir))
    except Exception as error:
        raise ConfigError(schema.describe_error(error)) from None
    with open_dict(cfg):
        cfg.pop("hydra")
    return cfg, run_dir


def check_job(cfg: DictConfig, overrides: Sequence[str], multirun: bool) -> None:
    if cfg.resume is None:
        try:
            schema.check_config(cfg)
        except ConfigError:
            raise
        except Exception as error:
            raise ConfigError(schema.describe_error(error)) from None
        return
    if multirun:
        raise ConfigError(
            f"resume={cfg.resume!r} continues one run; to continue a sweep, launch it again with the same "
            "hydra.sweep.dir and each job resumes from its own checkpoint"
        )
    check_resume(Path(cfg.resume), [o for o in overrides if not o.startswith("resume=")], cfg)


def check_command_line(argv: Sequence[str], conf_dir: Path = CONF_DIR) -> int:
    """Composes and checks the config of every job the command line would run; returns the job count.

    Raises :class:`ConfigError` (one line) on the first bad job, before any job starts. Commands that
    only ask Hydra something (``--help``, ``--cfg job``, ``--info``) are left to Hydra: 0 jobs.
    """
    args = get_args_parser().parse_args(list(argv))
    if args.help or args.hydra_help or args.info or args.cfg or args.shell_completion:
        return 0
    overrides = parse_overrides(args.overrides)
    sweeps = [o for o in overrides if o.is_sweep_override()]
    if sweeps and not args.multirun:
        raise ConfigError(
            f"{sweeps[0].input_line} gives several values: add -m to sweep them, or write a list as key=[a,b]"
        )
    jobs = sweep_jobs(overrides)
    with initialize_config_dir(str(conf_dir), version_base="1.3"):
        for job in jobs:
            cfg, run_dir = compose_job(job)
            check_job(cfg, job, args.multirun)
            if not args.multirun:
                check_free(run_dir)  # before Hydra rewrites the run's .hydra/ record
    return len(jobs)


def composed(overrides: Sequence[str] = (), conf_dir: Path = CONF_DIR) -> DictConfig:
    """The default config with ``overrides``, composed by Hydra and checked by the schema (for the tools that
    are not Hydra apps: evaluation's reference policy, fidelity)."""
    with initialize_config_dir(str(conf_dir), version_base="1.3"):
        cfg, _ = compose_job(list(overrides))
    check_job(cfg, overrides, multirun=False)
    return cfg

"""The command line, checked before any job starts: every job of a sweep is composed and checked.

Hydra's own argument parser (the one ``hydra.main`` uses) reads the command line, and Hydra's basic sweeper
expands the sweep (``a=1,2 b=x,y``: the product); each job is composed with Hydra's compose API, its Hydra settings
(``hydra/launcher=...``) included, and checked by the schema (:func:`safedrive.config.schema.check_config`). The
first bad job stops the command with one line. This happens before ``hydra.main``: Hydra composes a run's config
before its callbacks run and reports a composition error in several lines, and it writes a run's ``.hydra/``
record before the task starts, so a refusal decided later would come too late.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra._internal.utils import get_args_parser
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import Override
from omegaconf import DictConfig, OmegaConf, open_dict

from safedrive.common.errors import ConfigError
from safedrive.config import schema
from safedrive.config.resume import check_free, check_resume, load_resume_state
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


def sweep_jobs(overrides: list[Override]) -> list[list[str]]:
    """Each job's overrides, as Hydra's basic sweeper makes them (the product of the sweep values)."""
    try:
        (jobs,) = BasicSweeper.split_arguments(overrides, max_batch_size=None)
    except Exception as error:  # a sweep the basic sweeper does not take (a range or an interval)
        raise ConfigError(schema.describe_error(error)) from None
    return jobs


def compose_job(overrides: list[str], num: int | None = None) -> tuple[DictConfig, Path]:
    """The job's config and its run directory: a single run's, or with ``num`` the directory of a sweep's job
    ``num``. Its Hydra settings (the launcher and its keys) are composed and checked with it."""
    try:
        if num is None:
            cfg = compose("config", overrides=overrides, return_hydra_config=True)
            run_dir = Path(str(cfg.hydra.run.dir))
        else:
            cfg = compose("config", overrides=[*overrides, f"hydra.job.num={num}"], return_hydra_config=True)
            run_dir = Path(str(cfg.hydra.sweep.dir)) / str(cfg.hydra.sweep.subdir)
    except Exception as error:
        raise ConfigError(schema.describe_error(error)) from None
    with open_dict(cfg):
        cfg.pop("hydra")
    return cfg, run_dir


def check_job(cfg: DictConfig, overrides: Sequence[str], multirun: bool) -> schema.Config | None:
    """The job's checked config (None for a resume, which is checked against its run's saved config)."""
    if cfg.resume is None:
        try:
            return schema.check_config(cfg)
        except ConfigError:
            raise
        except Exception as error:
            raise ConfigError(schema.describe_error(error)) from None
    if multirun:
        raise ConfigError(
            f"resume={cfg.resume!r} continues one run; to continue a sweep, launch it again with the same "
            "hydra.sweep.dir and each job resumes from its own checkpoint"
        )
    check_resume(Path(cfg.resume), [o for o in overrides if not o.startswith("resume=")], cfg)
    return None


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
        for num, job in enumerate(jobs):
            cfg, run_dir = compose_job(job, num if args.multirun else None)
            run = check_job(cfg, job, args.multirun)
            # Before Hydra rewrites the run's .hydra/ record: a directory that another trainer holds, or whose
            # checkpoint is of another config, is refused now.
            check_free(run_dir)
            if run is not None:
                load_resume_state(run_dir, OmegaConf.to_container(OmegaConf.structured(run), resolve=True))
    return len(jobs)


def composed(overrides: Sequence[str] = (), conf_dir: Path = CONF_DIR) -> DictConfig:
    """The default config with ``overrides``, composed by Hydra and checked by the schema (for the tools that
    are not Hydra apps: evaluation's reference policy, fidelity)."""
    with initialize_config_dir(str(conf_dir), version_base="1.3"):
        cfg, _ = compose_job(list(overrides))
    check_job(cfg, overrides, multirun=False)
    return cfg

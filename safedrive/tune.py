"""Tune: a resumable Optuna study over any config keys, with the safety-return Pareto front as its result.

    python -m safedrive.tune                                   # the driver study (conf/study/driver.yaml)
    python -m safedrive.tune study.n_trials=30 study.n_jobs=2  # any key of the study, as a Hydra override
    python -m safedrive.tune study=<name>                      # another study file in conf/study/

Each trial is an ordinary run directory under ``<study.dir>/trials/`` (``evaluate``, ``report`` and ``frontier``
read it like any other), trained with the study's ``train`` overrides and the trial's sampled values, and scored by
its final evaluation (``eval_final.json``). The study is Optuna's RDB storage in ``<study.dir>/study.db``:
relaunching the same command resumes it, and ``optuna-dashboard sqlite:///<study.dir>/study.db`` shows it. At the
end, the Pareto front goes to ``pareto.md`` and ``pareto.png`` in the study's directory, with the commands that
retrain its trials with more seeds.
"""

from __future__ import annotations

import shlex
import signal
import sys
from collections.abc import Sequence

from hydra import compose, initialize_config_dir

from safedrive.common.errors import ConfigError, Terminated
from safedrive.config import schema
from safedrive.config.cli import parse_overrides
from safedrive.config.variants import CONF_DIR
from safedrive.tuning.spec import load_spec
from safedrive.tuning.study import Study, front_figure, front_table, trials_table


def main(argv: Sequence[str] | None = None) -> Study:
    overrides = list(sys.argv[1:] if argv is None else argv)
    if {"-h", "--help"} & set(overrides):
        print(__doc__)
        sys.exit(0)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        parse_overrides(overrides)  # one line on a malformed override
        try:
            with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
                cfg = compose("tune", overrides=overrides)
        except Exception as error:
            raise ConfigError(schema.describe_error(error)) from None
        study = Study(load_spec(cfg))
        study.run()
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, Terminated) as stop:
        signum = getattr(stop, "signum", signal.SIGINT)
        command = " ".join(["python -m safedrive.tune", *map(shlex.quote, overrides)])
        print(
            f"stopped by {signal.Signals(signum).name}; the running trials kept their checkpoints; resume: {command}",
            file=sys.stderr,
        )
        sys.exit(128 + signum)
    finally:
        signal.signal(signal.SIGTERM, previous)
    report(study)
    return study


def report(study: Study) -> None:
    table = front_table(study.spec, study.optuna)
    every = "\n".join(trials_table(study.spec, study.optuna.trials))
    (study.spec.path / "pareto.md").write_text(
        f"# Study {study.spec.name}\n\n## The Pareto front\n\n{table}\n\n## Every trial\n\n{every}\n"
    )
    figure = front_figure(study.spec, study.optuna, study.spec.path / "pareto.png")
    print(f"\nPareto front of {study.spec.name} ({study.spec.path / 'pareto.md'}, {figure}):\n\n{table}")
    print(f"\nopen the study: optuna-dashboard {study.spec.storage}")


def _terminate(signum: int, frame: object) -> None:
    raise Terminated(signum)


if __name__ == "__main__":
    main()

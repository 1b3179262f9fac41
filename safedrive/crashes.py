"""Which episodes crash, against a reference policy evaluated on the same episodes.

    python -m safedrive.crashes outputs/reference/teacher/eval.json outputs/multirun/<time>
    python -m safedrive.crashes REF.json RUN1 RUN2 --eval eval_gym.json --out shared.json

``REFERENCE`` is an ``eval.json`` of ``safedrive.evaluate`` (a reference policy's, ``--rule``, or a run's); each
``PATH`` is a run directory or a multirun directory of runs, whose ``--eval`` file (default ``eval.json``) must
hold the same episodes (eval seed, episodes, backend and envs). Per run it prints the episodes that crash in
both, in the run alone and in the reference alone, and McNemar's exact p-value on those two
(``safedrive.analysis.shared``); ``--out`` also writes them as JSON. A student that beats its teacher avoids
some of the teacher's crashes; one that copies it crashes where the teacher does, and more.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from safedrive.analysis.shared import shared_crashes
from safedrive.config.errors import ConfigError, OneLineParser
from safedrive.training.checkpoint import find_runs


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("reference", type=Path, help="the reference's eval.json")
    parser.add_argument("paths", type=Path, nargs="+", help="run directories or multirun directories of runs")
    parser.add_argument("--eval", default="eval.json", help="each run's evaluation file (default eval.json)")
    parser.add_argument("--out", type=Path, help="also write the counts to this JSON file")
    args = parser.parse_args(argv)
    if not args.reference.is_file():
        parser.error(f"reference={args.reference} is not allowed; reference must be an eval.json file")
    return args


def evaluations(paths: Sequence[Path], name: str) -> dict[str, dict]:
    """Each run's evaluation file under ``paths``, by run directory, read before any counting starts."""
    found = {}
    for path in paths:
        for run in find_runs(path):
            file = run / name
            if not file.is_file():
                raise ConfigError(f"--eval={name} is not allowed; {run} has no {name}: run safedrive.evaluate first")
            found[str(run)] = json.loads(file.read_text())
    return found


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        reference = json.loads(args.reference.read_text())
        rows = {
            run: shared_crashes(reference, evaluation) for run, evaluation in evaluations(args.paths, args.eval).items()
        }
    except (ConfigError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(
        f"crashing episodes against {args.reference} ({reference['episodes']} episodes, seed {reference['eval_seed']})"
    )
    print("| run | both | run only | reference only | McNemar p |")
    print("|---|---|---|---|---|")
    for run, row in rows.items():
        print(f"| {run} | {row['both']} | {row['run_only']} | {row['reference_only']} | {row['p_mcnemar']:.3g} |")
    if args.out is not None:
        args.out.write_text(json.dumps({"reference": str(args.reference), "runs": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A last cloning pass of a teacher-guided student on its own aggregated dataset, the teacher's swerves weighted.

    python -m safedrive.refit outputs/runs/<run>/snapshots/400000 outputs/refit/seed1
    python -m safedrive.evaluate outputs/refit/seed1

RUN is a run or snapshot directory of a kickstart student trained with ``variant.agent.aggregate`` (its
``checkpoint.pt`` holds the dataset). The pass (``safedrive.agents.refit``) trains its actor alone on those
states toward the teacher's actions, each state where the teacher's last-moment swerve acts weighing
``--swerve-weight``. OUT gets the policy as a checkpoint that ``safedrive.evaluate`` reads like a run, the run's
``config.yaml``, and ``refit.json`` (the settings, and the fit before the pass and after each epoch).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from tqdm import tqdm

from safedrive.agents.refit import RefitSettings, aggregated, refit
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint, save_checkpoint
from safedrive.policies.reference import load_actor, policy_shape

RECORD = "refit.json"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    defaults = RefitSettings()
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run or snapshot directory with the aggregated dataset")
    parser.add_argument("out", type=Path, help="the folder for the refitted policy (must hold no checkpoint)")
    parser.add_argument("--swerve-weight", type=float, default=defaults.swerve_weight, help="(default %(default)s)")
    parser.add_argument("--epochs", type=int, default=defaults.epochs, help="passes (default %(default)s)")
    parser.add_argument("--lr", type=float, default=defaults.lr, help="Adam's rate (default %(default)s)")
    parser.add_argument("--minibatch", type=int, default=defaults.minibatch, help="(default %(default)s)")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="the shuffles' seed (default %(default)s)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1: one core's numbers)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    for flag, low in (("swerve_weight", 0), ("epochs", 1), ("minibatch", 1), ("seed", 0), ("threads", 1)):
        if getattr(args, flag) < low:
            parser.error(f"--{flag.replace('_', '-')}={getattr(args, flag)} is not allowed; it must be >= {low}")
    if not args.lr > 0:
        parser.error(f"--lr={args.lr} is not allowed; it must be > 0")
    if (args.out / CHECKPOINT).exists():
        parser.error(f"out={str(args.out)!r} already holds a {CHECKPOINT}; give a new folder")
    return args


def prepare(args: argparse.Namespace) -> tuple[dict[str, Any], Any, Any, tuple[torch.Tensor, torch.Tensor]]:
    """The run's checkpoint, its actor, its teacher and its dataset; a run that cannot be refitted is a one-line
    error."""
    if not (args.run / CHECKPOINT).is_file() or not (args.run / "config.yaml").is_file():
        raise ConfigError(f"run={str(args.run)!r}: no {CHECKPOINT} and config.yaml there")
    state = load_checkpoint(args.run / CHECKPOINT)
    teacher_node = state["config"].get("variant", {}).get("agent", {}).get("teacher")  # upgraded on load
    if teacher_node is None:
        raise ConfigError(f"run={str(args.run)!r}: its variant has no teacher (variant.agent.teacher)")
    try:
        dataset = aggregated(state)
    except ConfigError as error:
        raise ConfigError(f"run={str(args.run)!r}: {error}") from None
    teacher = instantiate(teacher_node)
    if args.swerve_weight != 1 and teacher.last_ttc is None:
        raise ConfigError(f"--swerve-weight={args.swerve_weight}: the run's teacher has no last_ttc (no swerves)")
    return state, load_actor(state, *policy_shape(state)), teacher, dataset


def run(args: argparse.Namespace) -> dict[str, Any]:
    state, actor, teacher, (observation, taught) = prepare(args)
    torch.set_num_threads(args.threads)
    settings = RefitSettings(args.swerve_weight, args.epochs, args.lr, args.minibatch, args.seed)
    steps = args.epochs * -(-len(taught) // args.minibatch)
    with tqdm(total=steps, unit="minibatch", desc=str(args.out), disable=args.no_progress) as progress:
        fitted = refit(actor.train(), teacher, observation, taught, settings, lambda: progress.update())
    args.out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(args.out / CHECKPOINT, {"policy": actor.state_dict()}, state["config"], state["frames"])
    shutil.copyfile(args.run / "config.yaml", args.out / "config.yaml")
    record = {"run": str(args.run), "states": len(taught), **dataclasses.asdict(settings), **fitted}
    (args.out / RECORD).write_text(json.dumps(record, indent=2))
    return record


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    try:
        record = run(args)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    before, after = record["before"], record["epochs"][-1]
    print(
        f"{record['states']} states; swerves copied {before['swerves_agreed']} -> {after['swerves_agreed']} of "
        f"{after['swerves']}, false lane changes {before['false_changes']} -> {after['false_changes']}, agreement "
        f"{before['agreement']:.4f} -> {after['agreement']:.4f}; evaluate: python -m safedrive.evaluate {args.out}"
    )
    return record


if __name__ == "__main__":
    main()

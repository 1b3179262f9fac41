"""Hindsight corrections of a teacher's or a trained policy's crashes on EnvPool: how many of its crashes one
changed action avoids, and that action for each.

    python -m safedrive.hindsight outputs/hindsight/early +experiment=driver_kickstart_dagger --episodes 2000
    python -m safedrive.hindsight outputs/hindsight/early +experiment=driver_kickstart_dagger --workers 2
    python -m safedrive.hindsight outputs/hindsight/student --policy outputs/refit/seed1 --workers 2

The driver is the config's ``variant.agent.teacher`` (the overrides compose the config as ``safedrive.train``
would), or with ``--policy RUN`` the run's trained policy, deterministic, on the run's env. It drives the first
episode of ``--episodes`` fresh one-env pools, seeded ``--seed + i``; at each crash the search
(``safedrive.analysis.hindsight``) replays the episode with one action changed, 1 to ``--lookback`` steps before
the crash, the same driver driving after it, until the ego stays clear for ``--horizon`` steps past the crash
step. Writes ``corrections.pt`` (the observations and their corrected actions) and ``hindsight.json`` (the
counts and each crash) into OUT. The default seeds (from 10**9) are far from the evaluation's (12345 on) and
training's (from ``seed * num_envs``) streams.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Iterator, Sequence
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from safedrive.analysis.hindsight import Correction, correct, summary
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint
from safedrive.config.cli import composed
from safedrive.envs.backends.envpool import pool_keywords
from safedrive.policies.reference import GreedyPolicy, load_actor, policy_shape

CORRECTIONS, OUT = "corrections.pt", "hindsight.json"
FIRST_SEED = 10**9


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path, help="the folder for corrections.pt and hindsight.json")
    parser.add_argument("overrides", nargs="*", help="config overrides naming a variant with a teacher")
    parser.add_argument("--policy", type=Path, help="a run or policy directory whose trained policy drives")
    parser.add_argument("--episodes", type=int, default=1000, help="episodes of the driver (default 1000)")
    parser.add_argument("--seed", type=int, default=FIRST_SEED, help=f"episode i's seed is seed + i ({FIRST_SEED})")
    parser.add_argument("--lookback", type=int, default=6, help="steps before each crash to search (default 6)")
    parser.add_argument("--horizon", type=int, default=5, help="steps after the crash step to stay clear (default 5)")
    parser.add_argument("--workers", type=int, default=1, help="processes, one core each (default 1)")
    args = parser.parse_intermixed_args(argv)  # overrides may come after the flags
    for flag, low in (("episodes", 1), ("lookback", 1), ("horizon", 0), ("workers", 1), ("seed", 0)):
        value = getattr(args, flag)
        if value < low:
            parser.error(f"--{flag}={value} is not allowed; --{flag} must be >= {low}")
    if args.seed + args.episodes >= 2**31:
        parser.error(f"--seed={args.seed} is not allowed; --seed + --episodes must be < 2**31 (EnvPool's seeds)")
    if args.policy is not None and args.overrides:
        parser.error(f"--policy={str(args.policy)!r} drives on its own run's config; give no overrides with it")
    if args.policy is not None and not (args.policy / CHECKPOINT).is_file():
        parser.error(f"--policy={str(args.policy)!r} is not allowed; it must be a directory with a {CHECKPOINT}")
    return args


def setup(overrides: Sequence[str], policy: Path | None = None) -> tuple[Any, dict[str, Any]]:
    """The driver and EnvPool's keywords for its env: the config's teacher, or ``policy``'s trained actor on its
    run's env; a config without a teacher is an error."""
    if policy is not None:
        state = load_checkpoint(policy / CHECKPOINT)
        env = state["config"]["env"]
        return GreedyPolicy(load_actor(state, *policy_shape(state))), pool_keywords(env["id"], env["config"])
    cfg = composed([*overrides, "backend=envpool"])
    teacher = OmegaConf.select(cfg, "variant.agent.teacher")
    if teacher is None:
        raise ConfigError(f"variant={cfg.variant.name} has no teacher; give a variant with variant.agent.teacher")
    env = OmegaConf.to_container(cfg.env, resolve=True)
    return instantiate(teacher), pool_keywords(env["id"], env["config"])


def worker(seed: int, overrides: Sequence[str], policy: Path | None, lookback: int, horizon: int) -> tuple[Any, Any]:
    torch.set_num_threads(1)
    teacher, kwargs = cached(tuple(overrides), policy)
    with torch.no_grad():
        return correct(kwargs, seed, teacher, lookback, horizon)


_CACHE: dict[tuple[tuple[str, ...], Path | None], tuple[Any, dict[str, Any]]] = {}


def cached(overrides: tuple[str, ...], policy: Path | None = None) -> tuple[Any, dict[str, Any]]:
    """:func:`setup`, once per process."""
    if (overrides, policy) not in _CACHE:
        _CACHE[overrides, policy] = setup(overrides, policy)
    return _CACHE[overrides, policy]


def results(args: argparse.Namespace) -> Iterator[tuple[Any, Any]]:
    seeds = range(args.seed, args.seed + args.episodes)
    job = partial(worker, overrides=args.overrides, policy=args.policy, lookback=args.lookback, horizon=args.horizon)
    if args.workers == 1:
        yield from map(job, seeds)
        return
    with get_context("spawn").Pool(args.workers) as pool:
        yield from pool.imap(job, seeds, chunksize=4)


def run(args: argparse.Namespace) -> dict[str, Any]:
    corrections: list[Correction] = []
    observations: list[torch.Tensor] = []
    start = time.monotonic()
    for done, (found, observation) in enumerate(results(args), start=1):
        if found is not None:
            corrections.append(found)
        if observation is not None:
            observations.append(observation)
        if done % 100 == 0 or done == args.episodes:
            elapsed = time.monotonic() - start
            print(
                f"{done}/{args.episodes} episodes, {len(corrections)} crashes, {len(observations)} corrected, "
                f"{elapsed / 60:.1f} min, ETA {elapsed / done * (args.episodes - done) / 60:.1f} min",
                flush=True,
            )
    corrected = [c for c in corrections if c.action is not None]
    args.out.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "observation": torch.stack(observations) if observations else torch.zeros(0, 0),
            "action": torch.tensor([c.action for c in corrected], dtype=torch.long),
            "teacher_action": torch.tensor([c.policy_action for c in corrected], dtype=torch.long),
        },
        args.out / CORRECTIONS,
    )
    record = {
        "overrides": list(args.overrides),
        "policy": None if args.policy is None else str(args.policy),
        "seed": args.seed,
        "lookback": args.lookback,
        "horizon": args.horizon,
        **summary(corrections, args.episodes, args.lookback),
        "crash_list": [c.as_dict() for c in corrections],
    }
    (args.out / OUT).write_text(json.dumps(record, indent=2))
    return record


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    try:
        cached(tuple(args.overrides), args.policy)  # a bad config fails here, before any episode or file
        record = run(args)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    print(
        f"{record['crashes']} crashes in {record['episodes']} episodes, {record['replayed']} replayed, "
        f"corrected within k steps: {record['corrected_within']}; wrote {args.out / CORRECTIONS}"
    )
    return record


if __name__ == "__main__":
    main()

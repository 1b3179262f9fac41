"""Fidelity of the envpool backend to the gym backend, under fixed policies, with 95% confidence intervals.

    python -m safedrive.fidelity                                  # 100 episodes per policy and backend
    python -m safedrive.fidelity --episodes 30 --policies idle random
    python -m safedrive.fidelity --checkpoint outputs/runs/<run>/checkpoint.pt
    python -m safedrive.fidelity --policies slower --episodes 200 --gym-workers 2   # stock env on 2 cores

Both backends run the same env config (``conf/env``) and the same policies:

- ``idle``: always IDLE; ``faster``: always FASTER; ``slower``: always SLOWER (what the trained agents
  converge to); ``random``: uniform over the 5 meta-actions (with ``--gym-workers``, every
  worker draws the same sequence of them);
- ``trained``: a checkpoint's policy, deterministic (``--checkpoint``).

For each, it reports the mean episode length, the crash rate, the mean speed (m/s) and the env reward
per step, each over episodes with a 95% Student-t interval, and whether the two backends' intervals
overlap.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from safedrive.analysis.episodes import run_episodes
from safedrive.analysis.stats import mean_ci
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.config.cli import composed
from safedrive.envs.backend import Backend
from safedrive.envs.backends.envpool import EnvPoolBackend
from safedrive.envs.backends.gym import GymBackend
from safedrive.envs.factory import make_env
from safedrive.envs.highway import META_ACTIONS
from safedrive.policies.reference import ConstantPolicy, RandomPolicy, load_policy

POLICIES = ["idle", "random", "faster", "slower"]
METRICS = ("episode length", "crash rate", "mean speed (m/s)", "reward per step")


def episodes(
    env_fn: Callable[[], Any], policy: Callable, count: int, seed: int, desc: str | None = None, workers: int = 1
) -> dict[str, torch.Tensor]:
    """Per-episode statistics of ``count`` episodes of a one-env ``env_fn``, stepped in ``workers``
    processes (``desc``: its progress bar's name)."""
    last, _ = run_episodes(env_fn, policy, count, workers, seed, desc=desc, processes=True)
    length = last["step_count"].reshape(-1).to(torch.float64)
    return {
        "episode length": length,
        "crash rate": (last["episode_collision"].reshape(-1) > 0).to(torch.float64),
        "mean speed (m/s)": last["episode_speed"].reshape(-1).to(torch.float64) / length,
        "reward per step": last["episode_env_reward"].reshape(-1).to(torch.float64) / length,
    }


def compare(
    env_cfg: Mapping[str, Any],
    backends: Mapping[str, Backend],
    policies: Mapping[str, Callable],
    count: int,
    seed: int,
) -> list[dict[str, Any]]:
    """One row per (policy, metric): each backend's (mean, low, high), the episode counts and the overlap.
    The gym backend's episodes are spread over its ``num_workers`` processes."""
    rows = []
    for name, policy in policies.items():
        results = {}
        for backend, backend_cfg in backends.items():
            env_fn = partial(make_env, env_cfg, backend_cfg)  # the plain task: no safety transforms
            workers = backend_cfg.episode_workers
            results[backend] = episodes(env_fn, policy, count, seed, f"{name} ({backend})", workers)
        for metric in METRICS:
            row: dict[str, Any] = {"policy": name, "metric": metric}
            for backend, values in results.items():
                row[backend] = mean_ci(values[metric])
                row[f"{backend} episodes"] = values[metric].numel()
            (_, lo_a, hi_a), (_, lo_b, hi_b) = (row[b] for b in backends)
            row["overlap"] = lo_a <= hi_b and lo_b <= hi_a
            rows.append(row)
    return rows


def markdown(rows: Sequence[Mapping[str, Any]], backends: Sequence[str]) -> str:
    head = "| policy | metric | " + " | ".join(f"{b} (95% CI)" for b in backends) + " | CIs overlap |"
    lines = [head, "|" + "---|" * (len(backends) + 3)]
    for row in rows:
        cells = [f"{row[b][0]:.3f} [{row[b][1]:.3f}, {row[b][2]:.3f}]" for b in backends]
        lines.append(f"| {row['policy']} | {row['metric']} | " + " | ".join(cells) + f" | {row['overlap']} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100, help="episodes per policy and backend")
    parser.add_argument("--policies", nargs="*", default=["idle", "random", "faster"], choices=POLICIES)
    parser.add_argument("--checkpoint", type=Path, help="also compare this run's trained policy")
    parser.add_argument("--env-id", default="highway-v0")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gym-workers", type=int, default=1, help="processes that step the gym backend's episodes")
    args = parser.parse_args(argv)
    for flag, value in (("--episodes", args.episodes), ("--gym-workers", args.gym_workers)):
        if value < 1:
            parser.error(f"{flag}={value} is not allowed; {flag} must be >= 1")
    if args.checkpoint is not None and not args.checkpoint.is_file():
        parser.error(f"--checkpoint {args.checkpoint} is not a file")
    if not args.policies and args.checkpoint is None:
        parser.error("nothing to compare: give --policies or --checkpoint")

    try:
        env_cfg = OmegaConf.to_container(composed([f"env.id={args.env_id}", "backend=gym"]).env, resolve=True)
    except ConfigError as error:
        parser.error(str(error))
    backends: dict[str, Backend] = {
        "gym": GymBackend(name="gym", num_workers=args.gym_workers),
        "envpool": EnvPoolBackend.evaluation(1),
    }
    policies: dict[str, Callable] = {}
    for name in args.policies:
        policies[name] = RandomPolicy(args.seed) if name == "random" else ConstantPolicy(META_ACTIONS[name])
    if args.checkpoint is not None:
        policies["trained"] = load_policy(args.checkpoint)
    rows = compare(env_cfg, backends, policies, args.episodes, args.seed)
    counts = ", ".join(
        f"{row['policy']}: {row['gym episodes']} / {row['envpool episodes']}" for row in rows[:: len(METRICS)]
    )
    print(f"{args.env_id}, episodes (gym / envpool) per policy: {counts}\n")
    print(markdown(rows, list(backends)))


if __name__ == "__main__":
    main()

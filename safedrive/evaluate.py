"""Evaluate trained runs: N episodes of the final policy, every metric with a 95% confidence interval.

    python -m safedrive.evaluate outputs/runs/<run>                 # 100 episodes, deterministic policy
    python -m safedrive.evaluate outputs/multirun/<time>            # every run of a sweep
    python -m safedrive.evaluate <run> --stochastic --backend gym --episodes 30
    python -m safedrive.evaluate <run> --video 3                    # also 3 episodes to mp4 (gym backend)
    python -m safedrive.evaluate outputs/reference/rule --rule      # the hand-written reference policy
    python -m safedrive.evaluate <dir> --rule --constant slower --shield   # SLOWER throughout, behind the shield
    python -m safedrive.evaluate <dir> --rule --constant slower --change-ttc 20 --shield   # ... changing lanes early

Each run is evaluated on the plain task: the run's env config with no safety transform, so that every
variant is measured on the same thing. The policy is deterministic (the most likely meta-action) unless
``--stochastic``. The evaluation envs are seeded with ``--seed`` (default 12345), not the training seed;
both are recorded. Writes ``eval.json`` (``eval_stochastic.json``; on the gym backend ``eval_gym.json``,
``eval_gym_stochastic.json``) in each run directory:

- ``env_return``: the env's own (unshaped) episode return; ``episode_length`` (policy steps);
- ``collision_rate`` / ``deviation_rate``: the share of episodes with at least one collision / deviation;
- ``mean_speed`` (m/s, per episode) and ``distance`` (m: the sum of the speeds over the policy steps,
  times the policy period);
- ``collisions_per_100km``: all collisions over all distance.

Intervals: Student t for means, Wilson for rates, a delta-method t interval for collisions per 100 km.
With a batched backend each env contributes a fixed quota of its own first episodes, so short episodes
are not over-sampled by ending first.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from safedrive.analysis.evaluation import (
    DEFAULT_BACKEND,
    DEFAULT_ENVS,
    DEFAULT_SEED,
    EvalSetup,
    deployed_transforms,
    evaluate_rule,
    evaluate_run,
    fuller,
    result_name,
    setup_name,
    summarize,
    table,
)
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.config.checkpoint import checked_runs
from safedrive.config.schema import SEED_LIMIT
from safedrive.config.variants import CONF_DIR
from safedrive.envs.backend import registry
from safedrive.envs.highway import META_ACTIONS

__all__ = ["deployed_transforms", "main", "summarize", "table"]

ROADS = sorted(path.stem for path in (CONF_DIR / "env").glob("*.yaml"))  # the env config groups


def build_parser() -> OneLineParser:
    """The command line's arguments; :func:`parse_args` checks how they combine."""
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, help="a run directory, or a multirun directory of runs")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per run (default 100)")
    parser.add_argument("--backend", choices=list(registry()), default=DEFAULT_BACKEND)
    parser.add_argument("--num-envs", type=int, default=DEFAULT_ENVS, help=f"envpool envs (default {DEFAULT_ENVS})")
    parser.add_argument("--seed", type=int, default=DEFAULT_SEED, help=f"evaluation seed (default {DEFAULT_SEED})")
    parser.add_argument(
        "--rule",
        action="store_true",
        help="evaluate the hand-written reference policy (safedrive.policies.rule) into PATH",
    )
    parser.add_argument(
        "--ttc", type=float, help="with --rule: the rule's time-to-collision threshold in seconds (default 8)"
    )
    parser.add_argument(
        "--constant", choices=sorted(META_ACTIONS), help="with --rule: this meta-action throughout, not the rule"
    )
    parser.add_argument(
        "--change-ttc",
        type=float,
        metavar="S",
        help="with --constant: change to a clear lane where the rule at this time to collision (s) would",
    )
    parser.add_argument(
        "--last-ttc",
        type=float,
        metavar="S",
        help="with --constant --shield: swerve to a lane free ahead, gaps ignored, under this TTC ahead (s)",
    )
    parser.add_argument("--shield", action="store_true", help="with --rule: behind the shield variant's shield")
    parser.add_argument(
        "--env",
        choices=ROADS,
        default="highway",
        help="with --rule: the road (an env config group, default highway); off the straight roads --constant alone",
    )
    parser.add_argument("--stochastic", action="store_true", help="sample actions instead of the most likely one")
    parser.add_argument(
        "--bare", action="store_true", help="the agent alone, without its variant's shield (into eval_bare*.json)"
    )
    parser.add_argument("--video", type=int, default=0, metavar="K", help="record K episodes to mp4 (gym backend)")
    return parser


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.ttc is not None and args.constant is not None:
        parser.error("--ttc is not allowed with --constant: it is the rule's (the shield's: conf/variant/shield.yaml)")
    args.ttc = EvalSetup.ttc if args.ttc is None else args.ttc
    for flag, value, low in (
        ("--episodes", args.episodes, 1),
        ("--num-envs", args.num_envs, 1),
        ("--video", args.video, 0),
        ("--ttc", args.ttc, 0),
        ("--change-ttc", 0 if args.change_ttc is None else args.change_ttc, 0),
        ("--last-ttc", 0 if args.last_ttc is None else args.last_ttc, 0),
    ):
        if not value >= low:  # a NaN is refused too
            parser.error(f"{flag}={value} is not allowed; {flag} must be >= {low}")
    if not args.rule and (args.constant is not None or args.shield):
        parser.error("--constant and --shield describe a reference policy: give --rule as well")
    if args.change_ttc is not None and args.constant is None:
        parser.error("--change-ttc changes the lanes of a constant meta-action: give --rule --constant as well")
    if args.env != "highway" and not args.rule:
        parser.error("--env names the road of a reference policy: give --rule as well (a run's road is its own)")
    if args.last_ttc is not None and (args.constant is None or not args.shield):
        parser.error("--last-ttc swerves where the shield brakes: give --rule --constant --shield as well")
    top = SEED_LIMIT - args.num_envs  # EnvPool seeds env i with seed + i, in int32
    if not 0 <= args.seed <= top:
        parser.error(f"--seed={args.seed} is not allowed; --seed must be in [0, {top}]")
    args.num_envs = min(args.num_envs, args.episodes)  # no env without an episode to run
    return args


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(argv)
    setup = EvalSetup(**{key: value for key, value in vars(args).items() if key not in ("path", "rule")})
    try:
        runs = [args.path] if args.rule else checked_runs(args.path)
        name = result_name(args.backend, args.stochastic) if args.rule else setup_name(setup)
        for run in runs:
            held = fuller(run / name, args.episodes)
            if held is not None:
                print(
                    f"replacing {run / name} ({held} episodes) with an evaluation of {args.episodes}", file=sys.stderr
                )
        results = [evaluate_rule(args.path, setup)] if args.rule else [evaluate_run(run, setup) for run in runs]
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    print(f"{args.episodes} episodes per run, {results[0]['policy']} policy, {args.backend} backend, seed {args.seed}")
    print(table(results))
    for run, result in zip(runs, results, strict=True):
        videos = f"; videos in {run / 'videos'}" if result.get("videos") else ""
        print(f"wrote {run / name}{videos}")
    return results


if __name__ == "__main__":
    main()

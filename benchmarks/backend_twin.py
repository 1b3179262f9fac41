"""Where EnvPool and stock highway-env part: the same start states, stepped on both under one policy.

    python benchmarks/backend_twin.py                                  # 40 episodes of constant SLOWER
    python benchmarks/backend_twin.py --episodes 4                     # a quick check of the harness
    python benchmarks/backend_twin.py --policy teacher --change-ttc 20 --shield --last-ttc 1.5   # the driver's teacher
    python benchmarks/backend_twin.py --policy zoo/swerving_teacher_students/seed1   # a trained policy, greedy

For episode ``k``, stock highway-env is started from the start state of a one-env EnvPool pool seeded ``seed + k``
(:mod:`safedrive.analysis.twin`). At each step each backend's own observation goes through the policy, each backend
takes its own action, and every vehicle's position and speed are compared (tolerance 1e-3). Where the vehicles part,
stock is played again with EnvPool's tie-break for the traffic cars' lane changes.

Policies: a constant meta-action (``slower``, ``idle``, ``faster``, ``left``, ``right``); ``rule``, the hand-written
rule; ``teacher``, the Teacher of the flags below, with ``safedrive.evaluate --rule``'s meanings and defaults
(constant ``slower``; behind the shield with ``--shield`` or ``--last-ttc``); or a run directory or
``checkpoint.pt``: its actor alone, greedy, on the env config it was trained on (else Table 1's, ``conf/env``).

Prints a line per episode, then each backend's crash rate, the paired difference (stock minus EnvPool, a 95% t
interval over episodes), the twins equal to the end, and those that parted with their step and cause. In one
process on the shared development machine, 40 constant-SLOWER episodes take about 9 minutes, and 30 of the teacher
or a trained driver about as long (docs/fidelity.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from safedrive.analysis.twin import CAUSES, summary, trained_policy, twin_episodes
from safedrive.analysis.twin import reference_policy as reference
from safedrive.common.errors import ConfigError
from safedrive.config.cli import composed
from safedrive.envs.highway import META_ACTIONS

REFERENCES = (*sorted(META_ACTIONS), "rule", "teacher")
TEACHER_FLAGS = ("constant", "shield", "ttc", "change_ttc", "last_ttc")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1000, help="the first pool's seed (episode k: seed + k)")
    parser.add_argument("--policy", default="slower", help=f"{', '.join(REFERENCES)}, or a run directory or checkpoint")
    parser.add_argument("--workers", type=int, default=1, help="processes, one episode at a time each")
    parser.add_argument("--duration", type=int, help="policy steps per episode (default: the env config's)")
    teacher = parser.add_argument_group("the teacher's (and the rule's) flags, as safedrive.evaluate --rule takes")
    teacher.add_argument("--constant", choices=sorted(META_ACTIONS), help="the teacher's meta-action (default slower)")
    teacher.add_argument("--shield", action="store_true", help="behind the time-to-collision shield")
    teacher.add_argument("--ttc", type=float, help="the rule's and the shield's time to collision, s (default 8)")
    teacher.add_argument("--change-ttc", type=float, metavar="S", help="change lanes where the rule at S would")
    teacher.add_argument("--last-ttc", type=float, metavar="S", help="swerve to a lane free ahead under S")
    return parser


def policy_and_config(args: argparse.Namespace, parser: argparse.ArgumentParser) -> tuple[Any, dict, str]:
    """The policy of ``--policy``, the env config to run it on, and its name."""
    env = OmegaConf.to_container(composed(["backend=gym"]).env, resolve=True)
    teacher = {key: getattr(args, key) for key in TEACHER_FLAGS}
    if args.policy not in REFERENCES:
        if any(value not in (None, False) for value in teacher.values()):
            parser.error("the teacher's flags describe --policy rule or teacher, not a trained policy")
        path = Path(args.policy)
        if not path.exists():
            parser.error(f"--policy {args.policy}: not one of {', '.join(REFERENCES)}, nor a run or checkpoint")
        try:
            policy, env = trained_policy(path)
        except ConfigError as error:
            parser.error(str(error))
        return policy, dict(env["config"]), f"trained {path}, greedy"
    if args.policy not in ("rule", "teacher") and any(value not in (None, False) for value in teacher.values()):
        parser.error("the teacher's flags describe --policy rule or teacher, not a constant")
    if args.policy == "rule" and any(teacher[key] not in (None, False) for key in TEACHER_FLAGS[2:] if key != "ttc"):
        parser.error("--policy rule takes --shield and --ttc only")
    try:
        policy = reference(args.policy, int(env["config"]["lanes_count"]), **teacher)
    except ConfigError as error:
        parser.error(str(error))
    name = (
        f"constant {args.policy.upper()}" if args.policy in META_ACTIONS else f"{args.policy} ({policy.extra_repr()})"
    )
    return policy, dict(env["config"]), name


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    if args.episodes < 1 or args.workers < 1 or (args.duration is not None and args.duration < 1):
        parser.error("--episodes, --workers and --duration must be >= 1")
    policy, config, name = policy_and_config(args, parser)
    if args.duration is not None:
        config["duration"] = args.duration
    episodes = []
    seeds = range(args.seed, args.seed + args.episodes)
    for episode in twin_episodes(config, seeds, policy, args.workers):
        episodes.append(episode)
        print(episode.line(), flush=True)
    print(f"\n{name}, {summary(episodes)}")
    print("causes:" + "".join(f"\n  {cause}: {meaning}" for cause, meaning in CAUSES.items()))


if __name__ == "__main__":
    main()

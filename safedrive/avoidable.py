"""Were a policy's crashes avoidable? On stock highway-env, a search of the actions before each crash.

    python -m safedrive.avoidable outputs/runs/<run>                       # 20 episodes, lookback 2
    python -m safedrive.avoidable outputs/multirun/<time> --episodes 10 --lookback 3
    python -m safedrive.avoidable outputs/reference/slower_shield --rule --constant slower --shield

The policy (a run's, deterministic, alone; or with ``--rule`` a reference policy of ``safedrive.evaluate``)
drives ``--episodes`` episodes of stock highway-env on the run's env config, episode ``i`` seeded with
``--seed + i``. At each crash the search (``safedrive.analysis.avoidable``) restarts from the state before each
of the last ``--lookback`` steps and tries every sequence of meta-actions from there, the policy driving again
after it; a crash is avoidable in ``k`` steps if a sequence of ``k`` changed actions keeps the ego clear for
``--horizon`` steps after the crash step. Writes ``avoidable.json`` into each run directory (or PATH) and prints
the shares with 95% Wilson intervals. Stock highway-env runs about 4 steps per second per core, and an
unavoidable crash costs up to ``5 + 25 + ...`` searched steps per lookback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from safedrive.analysis.avoidable import Policy, crash_search, summary
from safedrive.analysis.stats import wilson_ci
from safedrive.common.errors import ConfigError, OneLineParser
from safedrive.config.checkpoint import CHECKPOINT, checked_runs
from safedrive.config.cli import composed
from safedrive.config.saved import load_saved
from safedrive.envs.highway import META_ACTIONS
from safedrive.policies.reference import load_policy
from safedrive.policies.teacher import Teacher

OUT = "avoidable.json"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "path", type=Path, help="a run directory, a multirun directory of runs, or with --rule the output"
    )
    parser.add_argument("--episodes", type=int, default=20, help="episodes per run (default 20)")
    parser.add_argument("--seed", type=int, default=12345, help="episode i is reset with seed + i (default 12345)")
    parser.add_argument("--lookback", type=int, default=2, help="steps before each crash to search (default 2)")
    parser.add_argument("--horizon", type=int, default=5, help="steps after the crash step to stay clear (default 5)")
    parser.add_argument("--rule", action="store_true", help="a reference policy (as safedrive.evaluate --rule)")
    parser.add_argument("--constant", choices=sorted(META_ACTIONS), help="with --rule: this meta-action throughout")
    parser.add_argument("--shield", action="store_true", help="with --rule: behind the time-to-collision shield")
    parser.add_argument("--ttc", type=float, default=8.0, help="with --rule: the rule's and shield's TTC (default 8)")
    args = parser.parse_args(argv)
    for flag, value, low in (("--episodes", args.episodes, 1), ("--lookback", args.lookback, 1)):
        if value < low:
            parser.error(f"{flag}={value} is not allowed; {flag} must be >= {low}")
    if args.horizon < 0 or args.seed < 0:
        flag, value = ("--horizon", args.horizon) if args.horizon < 0 else ("--seed", args.seed)
        parser.error(f"{flag}={value} is not allowed; {flag} must be >= 0")
    if not args.rule and (args.constant is not None or args.shield):
        parser.error("--constant and --shield describe a reference policy: give --rule as well")
    return args


def trained(checkpoint: Path) -> Policy:
    actor = load_policy(checkpoint)

    def act(obs: np.ndarray) -> int:
        flat = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
        return int(actor(TensorDict({"observation": flat}, [1]))["action"].item())

    return act


def reference(args: argparse.Namespace, lanes: int) -> Policy:
    teacher = Teacher(lanes, constant=args.constant, shield=args.shield, ttc=args.ttc)
    return lambda obs: int(teacher(torch.as_tensor(obs, dtype=torch.float32).reshape(-1)).item())


def stock_env(env_cfg: dict[str, Any]) -> Any:
    import gymnasium
    import highway_env  # noqa: F401  (registers the scenarios)

    return gymnasium.make(env_cfg["id"], config=env_cfg["config"])


def searched(out: Path, name: str, policy: Policy, env_cfg: dict[str, Any], args: argparse.Namespace) -> dict:
    """The episodes and searches of one policy, into ``out/avoidable.json``."""
    crashes, driven = crash_search(
        lambda: stock_env(env_cfg), policy, args.episodes, args.seed, args.lookback, args.horizon
    )
    result = {
        "run": str(out),
        "policy": name,
        "seed": args.seed,
        "lookback": args.lookback,
        "horizon": args.horizon,
        "steps": driven,
        **summary(crashes, args.episodes, args.lookback),
        "crash_list": [crash.as_dict() for crash in crashes],
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / OUT).write_text(json.dumps(result, indent=2))
    return result


def table(results: Sequence[dict[str, Any]]) -> str:
    lookback = results[0]["lookback"]
    head = ["run", "episodes", "crashes", "replayed", *(f"avoidable in <= {k}" for k in range(1, lookback + 1))]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for result in results:
        n = result["replayed"]
        cells = []
        for k in range(1, lookback + 1):
            hits = result["avoidable_within"].get(k, 0)
            _, low, high = wilson_ci(hits, n) if n else (0.0, float("nan"), float("nan"))
            cells.append(f"{hits}/{n} [{low:.2f}, {high:.2f}]")
        rows.append(
            f"| {result['run']} | {result['episodes']} | {result['crashes']} | {n} | " + " | ".join(cells) + " |"
        )
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(argv)
    try:
        if args.rule:
            env_cfg = OmegaConf.to_container(composed(["backend=gym"]).env, resolve=True)
            name = f"{args.constant or 'rule'}{' + shield' if args.shield else ''}"
            policy = reference(args, int(env_cfg["config"]["lanes_count"]))
            results = [searched(args.path, name, policy, env_cfg, args)]
        else:
            results = []
            for run in checked_runs(args.path):
                env_cfg = OmegaConf.to_container(load_saved(run / "config.yaml").env, resolve=True)
                results.append(searched(run, "trained", trained(run / CHECKPOINT), env_cfg, args))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    print(f"{args.episodes} episodes per run on stock highway-env, seed {args.seed}, lookback {args.lookback}")
    print(table(results))
    return results


if __name__ == "__main__":
    main()

"""At every danger state of a driver's recorded episodes (drive.py's OUT.pt), which of the 5 meta-actions keep
the ego clear for HORIZON steps, the same policy driving after: each alternative replayed from the pool's seed,
the policy's own from its episode.

    python label.py POLICY STATES.pt OUT.pt --workers 2 --horizon 8
"""

import argparse
from functools import partial

import torch
from common import danger, pooled, setup

from safedrive.analysis import hindsight
from safedrive.envs.highway import N_ACTIONS


def work(episode: dict, run: str, horizon: int) -> dict:
    loaded = setup(run)
    policy, teacher, kwargs = loaded.policy, loaded.teacher, loaded.kwargs
    actions = episode["actions"].long().tolist()
    rows = []
    with torch.no_grad():
        for t in torch.nonzero(danger(teacher, episode["obs"].float())).flatten().tolist():
            until = t + 1 + horizon
            clear = []
            for action in range(N_ACTIONS):
                if action == actions[t]:
                    clear.append(episode["crash"] is None or episode["crash"] > until)
                else:
                    changed = [*actions[:t], action]
                    clear.append(bool(hindsight.clear_after(kwargs, episode["seed"], changed, policy, until)))
            rows.append((t, clear))
    return {"seed": episode["seed"], "rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("states")
    parser.add_argument("out")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--horizon", type=int, default=8)
    args = parser.parse_args()
    episodes = torch.load(args.states)
    got = pooled(partial(work, run=args.policy, horizon=args.horizon), episodes, args.workers, 8, 250)
    torch.save(got, args.out)
    print(args.out, sum(len(g["rows"]) for g in got), "danger states")


if __name__ == "__main__":
    main()

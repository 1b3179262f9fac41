"""At every danger state of a driver's recorded episodes (drive.py's OUT.pt), which of the 5 meta-actions keep
the ego clear for HORIZON steps, the same policy driving after: each alternative replayed from the pool's seed,
the policy's own from its episode.

    python label.py POLICY STATES.pt OUT.pt --workers 2 --horizon 8
"""

import torch
from common import danger, search, setup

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
    search(__doc__, work, horizon=8)


if __name__ == "__main__":
    main()

"""At every danger state of a driver's recorded episodes (drive.py's OUT.pt), the step at which each of the 5
meta-actions crashes, the same policy driving after to the episode's end (1-based; None: clear to the end).
label.py's flags for any horizon H are ``crash is None or crash > t + 1 + H``.

    python label_steps.py POLICY STATES.pt OUT.pt --workers 2
"""

import torch
from common import danger, search, setup

from safedrive.analysis.hindsight import Episode
from safedrive.envs.highway import N_ACTIONS


def crash_step(kwargs: dict, seed: int, actions: list[int], policy) -> int | None:
    """Replays ``actions``, then ``policy`` drives to the episode's end: the step it crashes on, or None."""
    episode = Episode(kwargs, seed)
    for action in actions:
        episode.step(action)
        if episode.crashed:
            return episode.steps
        if episode.over:
            return None
    while not episode.over:
        episode.step(int(policy(episode.observation)))
        if episode.crashed:
            return episode.steps
    return None


def work(episode: dict, run: str) -> dict:
    loaded = setup(run)
    actions = episode["actions"].long().tolist()
    rows = []
    with torch.no_grad():
        for t in torch.nonzero(danger(loaded.teacher, episode["obs"].float())).flatten().tolist():
            steps = [
                episode["crash"]
                if a == actions[t]
                else crash_step(loaded.kwargs, episode["seed"], [*actions[:t], a], loaded.policy)
                for a in range(N_ACTIONS)
            ]
            rows.append((t, steps))
    return {"seed": episode["seed"], "rows": rows}


def main() -> None:
    search(__doc__, work)


if __name__ == "__main__":
    main()

"""Evaluate mixture.py's actor (a policy directory's actor with fit_mixture.py's heads) on safedrive.evaluate's
own episodes (its measure(): the same envs, seeds, metrics and crash attribution), greedy on the mixture.

    python evaluate_mixture.py POLICY HEADS.pt OUT.json --seed 12345 --episodes 100
"""

import torch
from common import eval_args, evaluate, setup
from mixture import Mixture, load_heads
from torch import nn


class Greedy(nn.Module):
    """The mixture's greedy actions on a batch of flat observations; counts the steps where they differ from the
    student's."""

    def __init__(self, mixture: Mixture) -> None:
        super().__init__()
        self.mixture, self.swaps = mixture, 0

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        flat = observation.reshape(-1, observation.shape[-1])
        logits, _, student = self.mixture(flat)
        action = logits.argmax(-1)
        self.swaps += int((action != student.argmax(-1)).sum())
        return action.reshape(observation.shape[:-1])


def main() -> None:
    parser = eval_args(__doc__, "heads")
    args = parser.parse_args()
    loaded = setup(args.policy)
    greedy = Greedy(Mixture(loaded.actor, load_heads(args.heads)))
    evaluate(loaded, greedy, args.out, args.seed, args.episodes, {"run": args.policy, "heads": args.heads})


if __name__ == "__main__":
    main()

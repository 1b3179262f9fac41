"""Evaluate mixture.py's actor (a policy directory's actor with fit_mixture.py's heads) on safedrive.evaluate's
own episodes (its measure(): the same envs, seeds, metrics and crash attribution), greedy on the mixture.

    python evaluate_mixture.py POLICY HEADS.pt OUT.json --seed 12345 --episodes 100
"""

import argparse

import torch
from common import evaluate, setup
from mixture import Mixture, load_heads
from tensordict import TensorDict
from torch import nn

from safedrive.agents.models import policy_logits


class Greedy(nn.Module):
    """The mixture's greedy actions on a batch of flat observations; counts the steps where they differ from the
    student's."""

    def __init__(self, mixture: Mixture) -> None:
        super().__init__()
        self.mixture, self.swaps = mixture, 0

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        flat = observation.reshape(-1, observation.shape[-1])
        action = self.mixture(flat)[0].argmax(-1)
        student = policy_logits(self.mixture.actor, TensorDict({"observation": flat}, [flat.shape[0]])).argmax(-1)
        self.swaps += int((action != student).sum())
        return action.reshape(observation.shape[:-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("heads")
    parser.add_argument("out")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    loaded = setup(args.policy)
    greedy = Greedy(Mixture(loaded.actor, load_heads(args.heads)))
    evaluate(loaded, greedy, args.out, args.seed, args.episodes, {"run": args.policy, "heads": args.heads})


if __name__ == "__main__":
    main()

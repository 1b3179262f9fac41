"""Evaluate a policy directory with the escape gate on safedrive.evaluate's own episodes (its measure(): the
same envs, seeds, metrics and crash attribution): the policy's greedy action, replaced at the danger states by
the escape network's most likely clear action where that beats the policy's by more than --delta.

    python evaluate_gated.py POLICY GATE.pt OUT.json --seed 12345 --episodes 100 --delta 0.4
"""

import torch
from common import eval_args, evaluate, gated, load_gate, setup
from tensordict import TensorDict
from torch import nn

from safedrive.models.networks import policy_logits


class Gated(nn.Module):
    """The policy's greedy actions on a batch of flat observations, through the gate's rule; counts the swaps."""

    def __init__(self, actor: nn.Module, teacher: nn.Module, gate: dict, delta: float) -> None:
        super().__init__()
        self.actor, self.teacher, self.gate, self.delta, self.swaps = actor, teacher, gate, delta, 0

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        flat = observation.reshape(-1, observation.shape[-1])
        action = policy_logits(self.actor, TensorDict({"observation": flat}, [flat.shape[0]])).argmax(-1)
        action, swap = gated(self.gate, self.teacher, flat, action, self.delta)
        self.swaps += int(swap.sum())
        return action.reshape(observation.shape[:-1])


def main() -> None:
    parser = eval_args(__doc__, "gate")
    parser.add_argument("--delta", type=float, default=0.4)
    args = parser.parse_args()
    loaded = setup(args.policy)
    gate = Gated(loaded.actor, loaded.teacher, load_gate(args.gate), args.delta)
    extra = {"run": args.policy, "gate": args.gate, "delta": args.delta}
    evaluate(loaded, gate, args.out, args.seed, args.episodes, extra)


if __name__ == "__main__":
    main()

"""Evaluate a policy directory with the escape gate on safedrive.evaluate's own episodes (its measure(): the
same envs, seeds, metrics and crash attribution): the policy's greedy action, replaced at the danger states by
the escape network's most likely clear action where that beats the policy's by more than --delta.

    python evaluate_gated.py POLICY GATE.pt OUT.json --seed 12345 --episodes 100 --delta 0.4
"""

import argparse
import json

import torch
from common import gated, load_gate, setup
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from safedrive.agents.models import policy_logits
from safedrive.analysis.evaluation import EvalSetup, measure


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
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("gate")
    parser.add_argument("out")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--delta", type=float, default=0.4)
    args = parser.parse_args()
    loaded = setup(args.policy)
    gate = Gated(loaded.actor, loaded.teacher, load_gate(args.gate), args.delta)
    policy = TensorDictModule(gate, in_keys=["observation"], out_keys=["action"])
    setup_args = EvalSetup(episodes=args.episodes, seed=args.seed)
    with torch.no_grad():
        result = measure(loaded.state["config"]["env"], policy, setup_args, desc=args.policy)
    result |= {"run": args.policy, "gate": args.gate, "delta": args.delta, "swapped_steps": gate.swaps}
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    m = result["metrics"]
    means = [round(m[key]["mean"], 2) for key in ("env_return", "collisions_per_100km")]
    print(args.out, *means, result["crashes"], "crashes,", gate.swaps, "swapped steps")


if __name__ == "__main__":
    main()

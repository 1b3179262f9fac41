"""Drive a policy directory's greedy policy on fresh one-env EnvPool pools (episode i seeded FIRST + i), and
record each episode's observations, teacher labels, actions and crash step (1-based; None: no crash). With
--gate NET --delta D, at the danger states the escape network's most likely clear action replaces the policy's
where its probability beats the policy's action's by more than D (the gated hybrid). With --mixture HEADS, the
greedy action of mixture.py's actor (the policy with fit_mixture.py's heads).

    python drive.py POLICY OUT.pt --first 1500000000 --episodes 3000 --workers 2
    python drive.py POLICY OUT.pt --first 1600000000 --episodes 1000 --gate gate.pt --delta 0.4 --no-states
"""

import argparse
from functools import partial

import torch
from common import gated, load_gate, pooled, setup
from mixture import Mixture, load_heads

from safedrive.analysis import hindsight

_NETS: dict = {}


def work(seed: int, run: str, gate: str | None, delta: float, states: bool, mixture: str | None = None) -> dict:
    loaded = setup(run)
    drive, teacher = loaded.policy, loaded.teacher
    if mixture is not None:
        if mixture not in _NETS:
            _NETS[mixture] = Mixture(loaded.actor, load_heads(mixture))
        mixed = _NETS[mixture]

        def drive(obs: torch.Tensor) -> int:
            return int(mixed(obs[None])[0].argmax(-1)[0])

    if gate is not None:
        if gate not in _NETS:
            _NETS[gate] = load_gate(gate)
        net = _NETS[gate]

        def drive(obs: torch.Tensor) -> int:
            action = loaded.policy(obs).reshape(1)
            return int(gated(net, teacher, obs[None], action, delta)[0][0])

    with torch.no_grad():
        actions, observations, crash = hindsight.drive(loaded.kwargs, seed, drive)
        out = {"seed": seed, "crash": crash, "steps": len(actions)}
        if states:
            obs = torch.stack(observations)
            labels, taken = teacher(obs).to(torch.int8), torch.tensor(actions, dtype=torch.int8)
            out |= {"obs": obs.half(), "labels": labels, "actions": taken}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("out")
    parser.add_argument("--first", type=int, default=1_500_000_000)
    parser.add_argument("--episodes", type=int, default=3000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--gate")
    parser.add_argument("--delta", type=float, default=0.4)
    parser.add_argument("--mixture")
    parser.add_argument("--no-states", dest="states", action="store_false")
    args = parser.parse_args()
    job = partial(work, run=args.policy, gate=args.gate, delta=args.delta, states=args.states, mixture=args.mixture)
    seeds = list(range(args.first, args.first + args.episodes))
    got = pooled(job, seeds, args.workers, 4, 100, lambda got: f"{sum(r['crash'] is not None for r in got)} crashes, ")
    torch.save(got, args.out)
    print(args.out, "crashes", sum(r["crash"] is not None for r in got), "of", args.episodes)


if __name__ == "__main__":
    main()

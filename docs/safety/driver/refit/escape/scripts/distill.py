"""Fine-tune a refitted student (three epochs at 3e-5, minibatch 256, the teacher's swerves weighted 100, as
safedrive.refit) on its recorded episodes, with its danger states taught one of two targets, weighted WEIGHT:

- ``--target set``: where the teacher's action crashes within the horizon and another escapes, the search's clear
  actions (``-log`` of the policy's probability on them), from label.py's LABELS;
- ``--target gate``: the escape network's gated action where it beats the teacher's by more than ``--delta``.

Elsewhere the teacher's labels. Writes a policy directory (checkpoint.pt, config.yaml, distill.json).

    python distill.py POLICY STATES.pt OUT --target set --labels LABELS.pt --weight 10
    python distill.py POLICY STATES.pt OUT --target gate --gate GATE.pt --delta 0.4 --weight 10
"""

import argparse
import json
import shutil
from pathlib import Path

import torch
from common import danger, gated, load_gate, setup
from tensordict import TensorDict
from torch import nn

from safedrive.agents.refit import fit
from safedrive.config.checkpoint import save_checkpoint
from safedrive.models.networks import policy_logits


def targets(
    args: argparse.Namespace, obs: torch.Tensor, taught: torch.Tensor, episodes: list, teacher: nn.Module
) -> tuple[torch.Tensor, torch.Tensor]:
    """``[N, 5]`` the allowed actions of each state (one-hot for a plain label) and ``[N]`` where the danger
    target replaces the teacher's."""
    allowed = nn.functional.one_hot(taught, 5).bool()
    taught_here = torch.zeros(len(obs), dtype=torch.bool)
    if args.target == "set":
        starts, at = {}, 0
        for episode in episodes:
            starts[episode["seed"]], at = at, at + len(episode["obs"])
        for labelled in torch.load(args.labels):
            for t, flags in labelled["rows"]:
                i, flags = starts[labelled["seed"]] + t, torch.tensor(flags)
                if flags.any() and not flags[taught[i]]:
                    allowed[i], taught_here[i] = flags, True
        return allowed, taught_here
    where = danger(teacher, obs)
    action, swap = gated(load_gate(args.gate), teacher, obs[where], taught[where], args.delta)
    allowed[where] = nn.functional.one_hot(action, 5).bool()
    taught_here[where] = swap
    return allowed, taught_here


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("states")
    parser.add_argument("out", type=Path)
    parser.add_argument("--target", choices=("set", "gate"), required=True)
    parser.add_argument("--labels")
    parser.add_argument("--gate")
    parser.add_argument("--delta", type=float, default=0.4)
    parser.add_argument("--weight", type=float, default=10.0)
    args = parser.parse_args()
    loaded = setup(args.policy)
    state, actor, teacher = loaded.state, loaded.actor, loaded.teacher
    episodes = torch.load(args.states)
    obs = torch.cat([e["obs"] for e in episodes]).float()
    taught = torch.cat([teacher(chunk) for chunk in obs.split(20000)])
    allowed, here = targets(args, obs, taught, episodes, teacher)
    swerving = torch.cat([teacher.swerving(chunk) for chunk in obs.split(20000)])
    weights = torch.where(here, args.weight, torch.where(swerving, 100.0, 1.0))

    def agreed() -> float:
        with torch.no_grad():
            best = policy_logits(actor, TensorDict({"observation": obs[here]}, [int(here.sum())])).argmax(-1)
        return float(allowed[here].gather(1, best[:, None]).float().mean())

    record = {
        "policy": args.policy,
        "target": args.target,
        "weight": args.weight,
        "states": len(obs),
        "taught_states": int(here.sum()),
        "before": fit(actor, obs, taught, swerving),
        "agreed_before": agreed(),
    }
    opt = torch.optim.Adam([p for p in actor.parameters() if p.requires_grad], lr=3e-5)
    shuffle = torch.Generator().manual_seed(0)
    actor.train()
    for _ in range(3):
        for idx in torch.randperm(len(obs), generator=shuffle).split(256):
            logp = policy_logits(actor, TensorDict({"observation": obs[idx]}, [len(idx)])).log_softmax(-1)
            each = -torch.logsumexp(logp.masked_fill(~allowed[idx], float("-inf")), -1)
            loss = (each * weights[idx]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    actor.eval()
    record |= {"after": fit(actor, obs, taught, swerving), "agreed_after": agreed()}
    args.out.mkdir(parents=True, exist_ok=True)
    save_checkpoint(args.out / "checkpoint.pt", {"policy": actor.state_dict()}, state["config"], state["frames"])
    shutil.copyfile(Path(args.policy) / "config.yaml", args.out / "config.yaml")
    (args.out / "distill.json").write_text(json.dumps(record, indent=1))
    print(json.dumps(record))


if __name__ == "__main__":
    main()

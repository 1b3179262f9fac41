"""Fit the mixture's heads (mixture.py) on drive.py's states and label_steps.py's crash steps: the danger head on
every danger state and a sample of the others, the escape head on the danger states (the student's own action
crashes within --horizon steps and another action does not), the choice head on those escapes (the clear
actions, equally). With --holdout, the held-out pair's AUCs and the swaps the mixture would make on its danger
states, the student's own probabilities from POLICY.

    python fit_mixture.py POLICY HEADS.pt --data STATES1.pt STEPS1.pt [--data ...] [--holdout STATES.pt STEPS.pt]
"""

import argparse

import torch
from common import danger, feats, setup
from mixture import WIDTHS, Ensemble, Heads, Mixture
from torch import nn
from torch.nn.functional import binary_cross_entropy_with_logits as bce

NEGATIVES = 50_000  # non-danger states sampled per pair


def clear_flags(t: int, steps: list, horizon: int | None) -> list[bool]:
    """Whether each action stays clear for ``horizon`` steps after step ``t`` (None: to the episode's end)."""
    return [s is None or (horizon is not None and s > t + 1 + horizon) for s in steps]


def load_pair(states: str, labels: str, teacher: nn.Module, horizon: int | None, gen: torch.Generator) -> dict:
    """All of a pair's danger states (observations, own actions, clear flags) and a sample of its others."""
    episodes = {row["seed"]: row for row in torch.load(states)}
    obs, own, clear, others = [], [], [], []
    for labelled in torch.load(labels):
        episode = episodes[labelled["seed"]]
        flat = episode["obs"].float()
        mask = danger(teacher, flat)
        others.append(flat[~mask])
        for t, steps in labelled["rows"]:
            obs.append(flat[t])
            own.append(int(episode["actions"][t]))
            clear.append(torch.tensor(clear_flags(t, steps, horizon)))
    others = torch.cat(others)
    pick = torch.randperm(len(others), generator=gen)[:NEGATIVES]
    return {"obs": torch.stack(obs), "own": torch.tensor(own), "clear": torch.stack(clear), "others": others[pick]}


def targets(part: dict) -> tuple[torch.Tensor, torch.Tensor]:
    """The escape flags ``[N]`` and the choice targets ``[N, 5]`` (the clear actions, equally) of danger rows."""
    own_clear = part["clear"].gather(1, part["own"][:, None]).squeeze(1)
    escape = ~own_clear & part["clear"].any(1)
    choice = part["clear"].float() / part["clear"].sum(1, keepdim=True).clamp_min(1)
    return escape, choice


def fit(parts: list[dict], steps: int, seed: int) -> Heads:
    obs = torch.cat([p["obs"] for p in parts])
    others = torch.cat([p["others"] for p in parts])
    escape, choice = map(torch.cat, zip(*[targets(p) for p in parts], strict=True))
    every = torch.cat([obs, others])
    x = feats(every)
    torch.manual_seed(seed)
    heads = Heads(x.mean(0), x.std(0) + 1e-6, WIDTHS)
    is_danger = torch.cat([torch.ones(len(obs)), torch.zeros(len(others))])
    opt = torch.optim.Adam(heads.parameters(), 1e-3, weight_decay=1e-4)
    for _ in range(steps):
        d, e, c = heads.logits(every)
        loss = bce(d, is_danger) + bce(e[: len(obs)], escape.float())
        loss = loss - (choice[escape] * c[: len(obs)][escape].log_softmax(-1)).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return heads


def auc(score: torch.Tensor, label: torch.Tensor) -> float:
    """The probability that a random positive outscores a random negative (ties count half)."""
    order = score.argsort()
    ranks = torch.empty(len(score))
    ranks[order] = torch.arange(1, len(score) + 1, dtype=torch.float)
    pos = label.bool()
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def report(heads: Heads | Ensemble, part: dict, actor: nn.Module) -> None:
    """The held-out pair's AUCs and the mixture's swaps on its danger states."""
    escape, _ = targets(part)
    with torch.no_grad():
        members = heads.members if isinstance(heads, Ensemble) else [heads]
        d_in, e_in = (torch.stack(z).mean(0) for z in zip(*[m.logits(part["obs"])[:2] for m in members], strict=True))
        d_out = torch.stack([m.logits(part["others"])[0] for m in members]).mean(0)
        logits, g, _ = Mixture(actor, heads)(part["obs"])
        out_logits, _, out_student = Mixture(actor, heads)(part["others"])
        out_own = out_student.argmax(-1)
    is_danger = torch.cat([torch.ones(len(d_in)), torch.zeros(len(d_out))])
    print("danger AUC", round(auc(torch.cat([d_in, d_out]), is_danger), 4))
    print("others with sigmoid(danger) > 0.5:", int((d_out.sigmoid() > 0.5).sum()), "of", len(d_out))
    print("escape AUC", round(auc(e_in, escape), 4), "escapes", int(escape.sum()), "of", len(escape))
    pick = logits.argmax(-1)
    swap = pick != part["own"]
    good = part["clear"].gather(1, pick[:, None]).squeeze(1)
    own_clear = part["clear"].gather(1, part["own"][:, None]).squeeze(1)
    print("swaps", int(swap.sum()), "to a clear action", int((swap & good).sum()))
    print(
        "  escapes taken",
        int((swap & good & ~own_clear).sum()),
        "clear made crashing",
        int((swap & ~good & own_clear).sum()),
    )
    print("swaps at the sampled other states", int((out_logits.argmax(-1) != out_own).sum()), "of", len(out_own))
    for q in (0.1, 0.3, 0.5):
        print(f"  gate > {q}:", int((g > q).sum()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("out")
    parser.add_argument("--data", nargs=2, action="append", required=True, metavar=("STATES", "STEPS"))
    parser.add_argument("--holdout", nargs=2, metavar=("STATES", "STEPS"))
    parser.add_argument("--horizon", type=int, help="steps an escape stays clear (default: to the episode's end)")
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--members", type=int, default=1, help="heads fitted from different initial weights")
    args = parser.parse_args()
    loaded, gen = setup(args.policy), torch.Generator().manual_seed(0)
    parts = [load_pair(*pair, loaded.teacher, args.horizon, gen) for pair in args.data]
    members = [fit(parts, args.steps, seed) for seed in range(args.members)]
    heads = members[0] if len(members) == 1 else Ensemble(members)
    saved = {"members": [m.state_dict() for m in members], "mu": members[0].mu, "sd": members[0].sd}
    torch.save(saved | {"widths": list(WIDTHS), "horizon": args.horizon}, args.out)
    print(args.out, sum(len(p["obs"]) for p in parts), "danger states")
    if args.holdout:
        report(heads, load_pair(*args.holdout, loaded.teacher, args.horizon, gen), loaded.actor)


if __name__ == "__main__":
    main()

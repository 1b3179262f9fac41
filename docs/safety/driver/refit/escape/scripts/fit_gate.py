"""Fit the escape network: a 5-output MLP on the danger states of label.py's outputs, each output whether that
meta-action keeps the ego clear for the labels' horizon (binary cross-entropy, 300 full-batch Adam steps).

    python fit_gate.py GATE.pt --data STATES1.pt LABELS1.pt --data STATES2.pt LABELS2.pt
"""

import argparse

import torch
from common import feats
from torch import nn


def danger_rows(states: str, labels: str) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, dict]:
    """The danger states' observations ``[N, 70]``, clear flags ``[N, 5]``, episode seeds and teacher labels, and
    whether each episode crashed (by seed)."""
    episodes = {row["seed"]: row for row in torch.load(states)}
    obs, clear, seeds, taught = [], [], [], []
    for labelled in torch.load(labels):
        episode = episodes[labelled["seed"]]
        for t, flags in labelled["rows"]:
            obs.append(episode["obs"][t].float())
            clear.append(torch.tensor(flags))
            seeds.append(labelled["seed"])
            taught.append(int(episode["labels"][t]))
    crashed = {seed: row["crash"] is not None for seed, row in episodes.items()}
    return torch.stack(obs), torch.stack(clear), torch.tensor(seeds), torch.tensor(taught), crashed


def escape_net(width: int, out: int = 5) -> nn.Module:
    return nn.Sequential(nn.Linear(width, 128), nn.ReLU(), nn.Linear(128, 64), nn.ReLU(), nn.Linear(64, out))


def fit(x: torch.Tensor, clear: torch.Tensor, steps: int = 300) -> nn.Module:
    net = escape_net(x.shape[1], clear.shape[1])
    opt = torch.optim.Adam(net.parameters(), 1e-3, weight_decay=1e-4)
    for _ in range(steps):
        loss = nn.functional.binary_cross_entropy_with_logits(net(x), clear.float())
        opt.zero_grad()
        loss.backward()
        opt.step()
    return net


def data_args(doc: str | None) -> argparse.Namespace:
    """OUT and the repeated ``--data STATES LABELS`` pairs of this script and predict.py."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out")
    parser.add_argument("--data", nargs=2, action="append", required=True, metavar=("STATES", "LABELS"))
    return parser.parse_args()


def main() -> None:
    args = data_args(__doc__)
    torch.manual_seed(0)
    torch.set_num_threads(1)
    parts = [danger_rows(*pair) for pair in args.data]
    x, clear = feats(torch.cat([p[0] for p in parts])), torch.cat([p[1] for p in parts])
    mu, sd = x.mean(0), x.std(0) + 1e-6
    net = fit((x - mu) / sd, clear)
    torch.save({"net": net, "mu": mu, "sd": sd}, args.out)
    print(args.out, len(x), "danger states")


if __name__ == "__main__":
    main()

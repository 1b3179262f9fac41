"""How well the observation tells the escapes, held out by episode (5 folds of the episode seeds): the AUC of
an MLP for whether the teacher's action crashes within the horizon, whether any action escapes where it does,
and per action; and the offline count of a gated policy on the held-out folds, where an episode's outcome is
that of its first deviation (clear for the horizon or not), else its own.

    python predict.py OUT.json --data STATES1.pt LABELS1.pt [--data STATES2.pt LABELS2.pt]
"""

import json
from pathlib import Path

import torch
from common import feats
from fit_gate import danger_rows, data_args, fit

DELTAS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


def auc(score: torch.Tensor, y: torch.Tensor) -> float:
    order = score.argsort()
    ranks = torch.empty_like(score)
    ranks[order] = torch.arange(1, len(score) + 1, dtype=score.dtype)
    pos = y.bool()
    n1, n0 = pos.sum(), (~pos).sum()
    return float((ranks[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def held_out(x: torch.Tensor, y: torch.Tensor, seeds: torch.Tensor) -> torch.Tensor:
    """Out-of-fold sigmoid outputs of :func:`fit_gate.fit` on ``y`` ``[N, K]``."""
    x = (x - x.mean(0)) / (x.std(0) + 1e-6)
    out = torch.zeros(y.shape)
    for k in range(5):
        train, test = seeds % 5 != k, seeds % 5 == k
        torch.manual_seed(k)
        net = fit(x[train], y[train])
        with torch.no_grad():
            out[test] = net(x[test]).sigmoid()
    return out


def main() -> None:
    args = data_args(__doc__)
    torch.set_num_threads(1)
    result = {}
    for states, labels in args.data:
        obs, clear, seeds, taught, crashed = danger_rows(states, labels)
        x = feats(obs)
        stuck = ~clear.gather(1, taught[:, None]).squeeze(1)
        aucs = {"teacher_crashes": auc(held_out(x, stuck[:, None], seeds)[:, 0], stuck)}
        escape = clear.any(1) & stuck
        aucs["any_escape"] = auc(held_out(x[stuck], escape[stuck, None], seeds[stuck])[:, 0], escape[stuck])
        for a, name in ((0, "LANE_LEFT"), (2, "LANE_RIGHT"), (3, "FASTER")):
            aucs[name] = auc(held_out(x[stuck], clear[stuck, a : a + 1], seeds[stuck])[:, 0], clear[stuck, a])
        p = held_out(x, clear, seeds)
        result[Path(states).stem] = {
            "danger_states": len(obs),
            "teacher_crashes": int(stuck.sum()),
            "escapes": int(escape.sum()),
            "auc": aucs,
            "offline": offline(p, clear, taught, seeds, crashed),
        }
        print(json.dumps(result[Path(states).stem]))
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)


def offline(p: torch.Tensor, clear: torch.Tensor, taught: torch.Tensor, seeds: torch.Tensor, crashed: dict) -> list:
    base, rows = sum(crashed.values()), []
    for delta in DELTAS:
        saved = added = fired = 0
        for seed in seeds.unique().tolist():
            for i in torch.nonzero(seeds == seed).flatten().tolist():  # in step order
                best, lab = int(p[i].argmax()), int(taught[i])
                if best != lab and p[i, best] - p[i, lab] > delta:
                    fired += 1
                    saved += crashed[seed] and bool(clear[i, best])
                    added += (not crashed[seed]) and not bool(clear[i, best])
                    break
        rows.append(
            {
                "delta": delta,
                "episodes_deviating": fired,
                "saved": saved,
                "added": added,
                "crashes": base - saved + added,
                "of": base,
            }
        )
    return rows


if __name__ == "__main__":
    main()

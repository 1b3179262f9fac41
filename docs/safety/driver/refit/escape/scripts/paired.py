"""Crashing episodes of drivers on the same fresh episodes (drive.py outputs), each against a reference: crash
counts with Wilson 95% intervals, the episodes only one of the two crashes in, and McNemar's exact p.

    python paired.py OUT.json REFERENCE.pt OTHER.pt [OTHER.pt ...]
"""

import argparse
import json
from pathlib import Path

import torch

from safedrive.analysis.shared import mcnemar_p
from safedrive.analysis.stats import wilson_ci


def crashes(path: str) -> dict[int, int | None]:
    return {row["seed"]: row["crash"] for row in torch.load(path)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out")
    parser.add_argument("reference")
    parser.add_argument("others", nargs="+")
    args = parser.parse_args()
    ref = crashes(args.reference)
    rows = {}
    for path in [args.reference, *args.others]:
        got = crashes(path)
        assert got.keys() == ref.keys(), f"{path}: not the reference's episodes"
        n, k = len(got), sum(c is not None for c in got.values())
        only_ref = sum(ref[s] is not None and got[s] is None for s in ref)
        only_this = sum(got[s] is not None and ref[s] is None for s in ref)
        _, low, high = wilson_ci(k, n)
        rows[Path(path).stem] = {
            "episodes": n,
            "crashing": k,
            "rate": k / n,
            "low": low,
            "high": high,
            "only_reference": only_ref,
            "only_this": only_this,
            "mcnemar_p": mcnemar_p(only_ref, only_this),
        }
        print(Path(path).stem, rows[Path(path).stem])
    with open(args.out, "w") as f:
        json.dump({"reference": Path(args.reference).stem, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()

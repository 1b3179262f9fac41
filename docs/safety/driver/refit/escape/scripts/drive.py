"""Drive a policy directory's greedy policy on fresh one-env EnvPool pools (episode i seeded FIRST + i), and
record each episode's observations, teacher labels, actions and crash step (1-based; None: no crash). With
--gate NET --delta D, at the danger states the escape network's most likely clear action replaces the policy's
where its probability beats the policy's action's by more than D (the gated hybrid).

    python drive.py POLICY OUT.pt --first 1500000000 --episodes 3000 --workers 2
    python drive.py POLICY OUT.pt --first 1600000000 --episodes 1000 --gate gate.pt --delta 0.4 --no-states
"""

import argparse
import time
from functools import partial
from multiprocessing import get_context

import torch
from common import gated, load_gate, setup

from safedrive.analysis import hindsight

_GATE: dict = {}


def work(seed: int, run: str, gate: str | None, delta: float, states: bool) -> dict:
    loaded = setup(run)
    drive, teacher = loaded.policy, loaded.teacher
    if gate is not None:
        if gate not in _GATE:
            _GATE[gate] = load_gate(gate)
        net = _GATE[gate]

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
    parser.add_argument("--no-states", dest="states", action="store_false")
    args = parser.parse_args()
    job = partial(work, run=args.policy, gate=args.gate, delta=args.delta, states=args.states)
    start, got = time.monotonic(), []
    with get_context("spawn").Pool(args.workers) as pool:
        for i, row in enumerate(pool.imap(job, range(args.first, args.first + args.episodes), chunksize=4), 1):
            got.append(row)
            if i % 100 == 0:
                spent = time.monotonic() - start
                crashes = sum(r["crash"] is not None for r in got)
                eta = spent / i * (args.episodes - i) / 60
                print(
                    f"{i}/{args.episodes} episodes, {crashes} crashes, {spent / 60:.1f} min, ETA {eta:.1f} min",
                    flush=True,
                )
    torch.save(got, args.out)
    print(args.out, "crashes", sum(r["crash"] is not None for r in got), "of", args.episodes)


if __name__ == "__main__":
    main()

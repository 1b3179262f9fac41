"""Shared by the escape probe's scripts: a policy directory loaded once (its checkpoint, actor, greedy policy,
teacher and EnvPool keywords), the danger states, the escape network's features, the gate's one rule, a pool of
workers with progress, the search scripts' command line, and an evaluation on safedrive.evaluate's episodes."""

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import torch
from hydra.utils import instantiate
from tensordict.nn import TensorDictModule
from torch import nn

from safedrive.analysis.evaluation import EvalSetup, measure
from safedrive.config.checkpoint import load_checkpoint
from safedrive.envs.backends._envpool_config import envpool_kwargs
from safedrive.models.networks import closing_rate
from safedrive.policies.reference import GreedyPolicy, load_actor, policy_shape

DANGER_TTC = 5.0  # s: the danger states, where the time to collision ahead is under this
_CACHE: dict[str, "Loaded"] = {}


@dataclass
class Loaded:
    """A policy directory: its checkpoint ``state``, ``actor``, greedy ``policy`` on one flat observation, its
    config's ``teacher`` and the EnvPool keywords of its env."""

    state: dict[str, Any]
    actor: nn.Module
    policy: GreedyPolicy
    teacher: nn.Module
    kwargs: dict[str, Any]


def setup(run: str) -> Loaded:
    """The policy directory ``run``, loaded once per process."""
    if run not in _CACHE:
        torch.set_num_threads(1)
        state = load_checkpoint(Path(run) / "checkpoint.pt")
        actor = load_actor(state, *policy_shape(state))
        teacher = instantiate(state["config"]["variant"]["agent"]["teacher"])
        env = state["config"]["env"]
        _CACHE[run] = Loaded(state, actor, GreedyPolicy(actor), teacher, envpool_kwargs(env["id"], dict(env["config"])))
    return _CACHE[run]


def danger(teacher: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """``[N]`` whether the time to collision ahead in the ego's lane is under DANGER_TTC."""
    vehicles, _, centre = teacher.beside.locate(obs)
    return teacher.beside.time_to_collision(vehicles, centre) < DANGER_TTC


def feats(obs: torch.Tensor) -> torch.Tensor:
    """``[N, 80]``: flat observations ``[N, 70]`` and each vehicle row's closing rate."""
    return torch.cat([obs, closing_rate(obs.reshape(-1, 10, 7)).flatten(1)], -1)


def load_gate(path: str) -> dict[str, Any]:
    """fit_gate.py's escape network and its feature statistics (a pickled module: not ``weights_only``)."""
    return torch.load(path, weights_only=False)


def gated(gate: dict[str, Any], teacher: nn.Module, obs: torch.Tensor, action: torch.Tensor, delta: float):
    """The gate's rule on flat observations ``[N, 70]`` and their actions ``[N]``: at a danger state, the escape
    network's most likely clear action where its probability beats ``action``'s by more than ``delta``. Returns
    the actions ``[N]`` and where they were swapped ``[N]``."""
    with torch.no_grad():
        p = gate["net"]((feats(obs) - gate["mu"]) / gate["sd"]).sigmoid()
    best = p.argmax(-1)
    gain = p.gather(1, best[:, None]).squeeze(1) - p.gather(1, action[:, None]).squeeze(1)
    swap = danger(teacher, obs) & (best != action) & (gain > delta)
    return torch.where(swap, best, action), swap


def pooled(
    job: Callable, items: list, workers: int, chunksize: int, every: int, note: Callable = lambda got: ""
) -> list:
    """``job`` on each of ``items`` in a spawned pool of ``workers``, in order; every ``every`` items a progress
    line with ``note(the results so far)`` and an ETA."""
    start, got = time.monotonic(), []
    with get_context("spawn").Pool(workers) as pool:
        for i, row in enumerate(pool.imap(job, items, chunksize=chunksize), 1):
            got.append(row)
            if i % every == 0:
                spent = time.monotonic() - start
                eta = spent / i * (len(items) - i) / 60
                print(f"{i}/{len(items)} episodes, {note(got)}{spent / 60:.1f} min, ETA {eta:.1f} min", flush=True)
    return got


def search(doc: str | None, work: Callable, horizon: int | None = None) -> None:
    """The command line of label.py and label_steps.py, ``POLICY STATES OUT [--workers W]`` (and ``--horizon``
    where ``horizon`` is its default): ``work(episode, run=POLICY[, horizon=H])`` on each of STATES' episodes in
    a pool, the rows saved to OUT."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument("states")
    parser.add_argument("out")
    parser.add_argument("--workers", type=int, default=2)
    if horizon is not None:
        parser.add_argument("--horizon", type=int, default=horizon)
    args = parser.parse_args()
    keywords = {"run": args.policy} | ({"horizon": args.horizon} if horizon is not None else {})
    got = pooled(partial(work, **keywords), torch.load(args.states), args.workers, 8, 250)
    torch.save(got, args.out)
    print(args.out, sum(len(g["rows"]) for g in got), "danger states")


def eval_args(doc: str | None, net: str) -> argparse.ArgumentParser:
    """The evaluate scripts' parser: ``POLICY NET OUT --seed --episodes`` (``net`` names the second argument)."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("policy")
    parser.add_argument(net)
    parser.add_argument("out")
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--episodes", type=int, default=100)
    return parser


def evaluate(loaded: Loaded, policy: nn.Module, out: str, seed: int, episodes: int, extra: dict[str, Any]) -> None:
    """``policy`` (flat observations to actions, counting its ``swaps``) on safedrive.evaluate's episodes of
    ``loaded``'s env: its ``measure``, with ``extra`` and the swapped steps added, written to ``out`` as JSON."""
    module = TensorDictModule(policy, in_keys=["observation"], out_keys=["action"])
    with torch.no_grad():
        result = measure(
            loaded.state["config"]["env"], module, EvalSetup(episodes=episodes, seed=seed), desc=extra["run"]
        )
    result |= extra | {"swapped_steps": policy.swaps}
    with open(out, "w") as f:
        json.dump(result, f, indent=1)
    means = [round(result["metrics"][key]["mean"], 2) for key in ("env_return", "collisions_per_100km")]
    print(out, *means, result["crashes"], "crashes,", policy.swaps, "swapped steps")

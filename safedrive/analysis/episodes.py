"""Whole episodes of a policy on a (batched) env: the one loop that evaluation and fidelity share.

With a batched backend each env contributes a fixed quota of its own first episodes, so short episodes
are not over-sampled by ending first.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import ExplorationType
from tqdm import tqdm

STEP_KEYS = ("action", ("next", "shielded"))  # what run_episodes keeps of every step
STEPS_PER_BATCH = 32  # policy steps per env in each collected batch: a highway-v0 episode is at most 100


def run_episodes(
    env_fn: Callable[[], Any],
    policy: Any,
    count: int,
    num_envs: int,
    seed: int,
    exploration: ExplorationType = ExplorationType.DETERMINISTIC,
    desc: str | None = None,
    processes: bool = False,
) -> tuple[TensorDictBase, TensorDictBase]:
    """The last step (``"next"``) of each of ``count`` episodes, and every step of those episodes: the
    agent's ``action``, and ``("next", "shielded")`` where a shield (:class:`transforms.ActionShield`) ran.

    Env ``i`` contributes its first ``count // num_envs`` (+1) episodes. With ``processes``, ``env_fn``
    makes one env and ``num_envs`` worker processes each step one (each its own seed, derived from ``seed``);
    without, ``env_fn`` makes a batch of ``num_envs`` envs in this process. With ``desc``, a progress bar
    (episodes done, rate and ETA) goes to stderr under that name.
    """
    quota = [count // num_envs + (i < count % num_envs) for i in range(num_envs)]
    torch.manual_seed(seed)
    common = {"frames_per_batch": num_envs * STEPS_PER_BATCH, "total_frames": -1, "exploration_type": exploration}
    if processes and num_envs > 1:
        collector = MultiSyncCollector([env_fn] * num_envs, policy, cat_results="stack", **common)
    else:
        collector = Collector(env_fn, policy, auto_register_policy_transforms=False, **common)
    collector.set_seed(seed)
    collector.reset()
    ends: list[list[TensorDictBase]] = [[] for _ in range(num_envs)]
    ended = [0] * num_envs  # episodes kept of each env
    steps: list[TensorDictBase] = []
    progress = tqdm(total=count, desc=desc, unit="episode", mininterval=10, disable=desc is None)
    try:
        for data in collector:
            data = data.reshape(num_envs, -1)
            for i, env_steps in enumerate(data):
                need = quota[i] - ended[i]
                if need <= 0:
                    continue
                done = env_steps["next", "done"].reshape(-1).nonzero().squeeze(-1)
                stop = int(done[need - 1]) + 1 if len(done) >= need else len(env_steps)
                ends[i].append(env_steps["next"][done[:need]])
                ended[i] += min(need, len(done))
                steps.append(env_steps[:stop].select(*STEP_KEYS, strict=False))
            progress.update(sum(ended) - progress.n)
            if all(got >= want for got, want in zip(ended, quota, strict=True)):
                break
    finally:
        progress.close()
        collector.shutdown()
    return torch.cat([chunk for chunks in ends for chunk in chunks]), torch.cat(steps)

"""Training seeds: runs of different seeds drive different traffic; a run of one seed drives the same twice."""

from __future__ import annotations

import torch

from safedrive.training.trainer import collector_seed
from tests.test_agent import agent_and_batch

ENVS = 8  # test_agent's SMALL


def first_observations(seed: int, *more: str) -> torch.Tensor:
    """Each env's first observation in the first batch of a run's collector (EnvPool, 8 envs)."""
    _, data = agent_and_batch("baseline", False, batch=True, more=(f"seed={seed}", *more))
    return data["observation"][:, 0]


def shared_rows(a: torch.Tensor, b: torch.Tensor) -> int:
    return sum(bool((row == b).all(-1).any()) for row in a)


def test_consecutive_seeds_share_no_env():
    """EnvPool seeds env i with its seed + i: seeded with 1 and 2, two runs would share 7 of their 8 envs."""
    one, two = first_observations(1), first_observations(2)
    assert shared_rows(one, one) == ENVS and len({tuple(row.tolist()) for row in one}) == ENVS
    assert shared_rows(one, two) == 0
    torch.testing.assert_close(first_observations(2), two, rtol=0, atol=0)
    # as runs saved before seed_blocks trained: seed 2's envs 0 to 6 are seed 1's envs 1 to 7
    old = [first_observations(seed, "seed_blocks=false") for seed in (1, 2)]
    assert shared_rows(*old) == ENVS - 1
    torch.testing.assert_close(old[1][:-1], old[0][1:], rtol=0, atol=0)


def test_each_seed_owns_a_block_of_env_seeds():
    blocks = [set(range(collector_seed(seed, 0, ENVS), collector_seed(seed, 0, ENVS) + ENVS)) for seed in range(5)]
    assert all(not blocks[i] & blocks[j] for i in range(5) for j in range(i + 1, 5))
    assert collector_seed(3, 2048, 64) == 2051 * 64  # a resumed run, 2048 frames in

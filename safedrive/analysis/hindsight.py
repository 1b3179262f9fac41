"""Hindsight corrections: for each crash of a reference policy on EnvPool, one changed action that avoids it.

EnvPool cannot copy a state, but its highway is deterministic: a fresh pool of one env seeded ``s`` replays its
first episode exactly when it is given the same actions. So a crash at step ``t`` of that episode can be asked
in hindsight whether one other action ``k`` steps before it (``k`` from 1 to ``lookback``), with the policy
driving again afterwards, keeps the ego clear of collisions for ``horizon`` steps after step ``t`` (or to the
episode's end). The latest such step and the first such action in meta-action order are the crash's
*correction*: the state the policy saw there and the action it should have taken.

This is expert iteration with hindsight (Anthony et al. 2017: an apprentice imitates a search that improves on
it), the search here seeing the traffic's future, which no policy can. The corrections are training data only;
what a student learns from them is deployed and evaluated alone. A crash that the policy's own actions do not
replay is counted as not replayed and not searched.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from safedrive.envs.backends.envpool import flat_observation
from safedrive.envs.highway import N_ACTIONS

Policy = Callable[[torch.Tensor], torch.Tensor]  # a flat observation -> a meta-action (a 0-d tensor)


@dataclass(frozen=True)
class Correction:
    """One crash: its episode's seed, the step it happened on (1-based), whether the policy's actions replayed
    it, and the correction found (``back`` steps before the crash, ``action`` instead of ``policy_action``), or
    ``None`` for both if none was found within the lookback."""

    seed: int
    step: int
    replayed: bool
    back: int | None = None
    action: int | None = None
    policy_action: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class Episode:
    """The first episode of a fresh one-env EnvPool pool, stepped one action at a time.

    Args:
        kwargs: EnvPool's keywords for ``highway-v0`` (``envpool_kwargs`` of an env config).
        seed: the pool's seed.
    """

    def __init__(self, kwargs: Mapping[str, Any], seed: int) -> None:
        import envpool

        self.pool = envpool.make_gymnasium("highway-v0", num_envs=1, num_threads=1, seed=seed, **kwargs)
        obs, _ = self.pool.reset()
        self.observation = self._flat(obs)
        self.steps, self.crashed, self.over = 0, False, False

    @staticmethod
    def _flat(obs: np.ndarray) -> torch.Tensor:
        return flat_observation(obs[0])

    def step(self, action: int) -> None:
        obs, _, terminated, truncated, info = self.pool.step(np.array([action], dtype=np.int32))
        self.observation = self._flat(obs)
        self.steps += 1
        self.crashed = bool(info["crashed"][0])
        self.over = bool(terminated[0] or truncated[0])


def drive(kwargs: Mapping[str, Any], seed: int, policy: Policy) -> tuple[list[int], list[torch.Tensor], int | None]:
    """``policy``'s first episode of seed ``seed``: its actions, the observations it acted on, and the step it
    crashed on (1-based; ``None`` if it did not)."""
    episode, actions, observations = Episode(kwargs, seed), [], []
    while not episode.over:
        observations.append(episode.observation)
        actions.append(int(policy(episode.observation)))
        episode.step(actions[-1])
        if episode.crashed:
            return actions, observations, episode.steps
    return actions, observations, None


def clear_after(
    kwargs: Mapping[str, Any], seed: int, actions: Sequence[int], policy: Policy, until: int
) -> bool | None:
    """Replays ``actions``, then lets ``policy`` drive to step ``until`` (or the episode's end): whether it stays
    clear of collisions. ``None`` if it crashed within ``actions`` themselves."""
    episode = Episode(kwargs, seed)
    for action in actions:
        episode.step(action)
        if episode.crashed:
            return None
        if episode.over:
            return True
    while episode.steps < until and not episode.over:
        episode.step(int(policy(episode.observation)))
        if episode.crashed:
            return False
    return True


def replays(kwargs: Mapping[str, Any], seed: int, actions: Sequence[int]) -> bool:
    """Whether ``actions`` from a fresh pool crash on the last of them, and not before."""
    episode = Episode(kwargs, seed)
    for action in actions:
        episode.step(action)
        if episode.crashed or episode.over:
            break
    return episode.crashed and episode.steps == len(actions)


def correct(
    kwargs: Mapping[str, Any], seed: int, policy: Policy, lookback: int, horizon: int
) -> tuple[Correction | None, torch.Tensor | None]:
    """``policy``'s first episode of seed ``seed`` and, if it crashes, the search for its correction: the
    correction and the observation it is made on (``None`` for both if the episode has no crash; the
    observation is ``None`` where no correction was found)."""
    actions, observations, crash = drive(kwargs, seed, policy)
    if crash is None:
        return None, None
    if not replays(kwargs, seed, actions):
        return Correction(seed, crash, replayed=False), None
    for back in range(1, min(lookback, crash) + 1):
        index = crash - back  # the 0-based step whose action changes
        for action in range(N_ACTIONS):
            if action == actions[index]:
                continue
            changed = [*actions[:index], action]
            if clear_after(kwargs, seed, changed, policy, crash + horizon):
                found = Correction(seed, crash, True, back, action, actions[index])
                return found, observations[index]
    return Correction(seed, crash, replayed=True), None


def summary(corrections: Sequence[Correction], episodes: int, lookback: int) -> dict[str, Any]:
    """Counts: episodes, crashes, replayed crashes, and of those the ones corrected within ``k`` steps, per
    ``k``."""
    replayed = [c for c in corrections if c.replayed]
    within = {k: sum(c.back is not None and c.back <= k for c in replayed) for k in range(1, lookback + 1)}
    actions = {a: sum(c.action == a for c in replayed) for a in range(N_ACTIONS)}
    return {
        "episodes": episodes,
        "crashes": len(corrections),
        "replayed": len(replayed),
        "corrected_within": within,
        "actions": actions,
    }

"""Were a policy's crashes avoidable? A search from the steps before each crash, on stock highway-env.

Stock highway-env's state can be copied (``copy.deepcopy`` of the unwrapped env), and its traffic follows fixed
rules once an episode has started, so a crash can be replayed from the steps before it with other actions. For
a crash at step ``t`` and each ``k`` from 1 to ``lookback``, the search restarts from the state before step
``t - k + 1`` and tries the sequences of ``k`` meta-actions depth first, dropping a branch once it crashes; after
the sequence the policy drives again. The crash was *avoidable in k steps* if some sequence keeps the ego clear
of collisions for ``horizon`` steps after the crash step (or to the episode's end). The smallest such ``k`` is
recorded; a crash that no sequence of ``lookback`` actions avoids is *not avoidable within the lookback*.

Replaying the policy's own actions from the copied state must crash at the same step. A crash that does not is
counted as not replayed (the copy was not faithful to the episode) and left out of the shares.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from safedrive.envs.highway import N_ACTIONS

Policy = Callable[[np.ndarray], int]  # a raw Kinematics observation (vehicles x features) -> a meta-action


@dataclass(frozen=True)
class Crash:
    """One crash and what the search found.

    ``avoided_in`` is the smallest number of steps before the crash whose actions, changed, avoid it (``None``:
    none up to the lookback); ``sequence`` is the first such sequence found.
    """

    episode: int
    step: int
    replayed: bool
    avoided_in: int | None
    sequence: tuple[int, ...] | None

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def step(env: Any, action: int) -> tuple[np.ndarray, bool, bool]:
    """One policy step of an unwrapped highway env: (observation, crashed, episode over)."""
    obs, _, terminated, truncated, _ = env.step(action)
    return obs, bool(env.vehicle.crashed), bool(terminated or truncated)


def drives_clear(env: Any, obs: np.ndarray, policy: Policy, steps: int) -> bool:
    """Whether ``policy`` drives ``env`` (changed in place) for ``steps`` steps, or to the episode's end, with no
    crash."""
    for _ in range(steps):
        obs, crashed, over = step(env, policy(obs))
        if crashed:
            return False
        if over:
            return True
    return True


def search(env: Any, obs: np.ndarray, depth: int, policy: Policy, after: int) -> tuple[int, ...] | None:
    """A sequence of ``depth`` meta-actions from ``env`` (left unchanged) after which ``policy`` drives ``after``
    steps with no crash, depth first in action order; ``None`` if there is none."""
    for action in range(N_ACTIONS):
        child = copy.deepcopy(env)
        child_obs, crashed, over = step(child, action)
        if crashed:
            continue
        if over:
            return (action,)
        if depth == 1:
            if drives_clear(child, child_obs, policy, after):
                return (action,)
            continue
        rest = search(child, child_obs, depth - 1, policy, after)
        if rest is not None:
            return (action, *rest)
    return None


def replays(env: Any, actions: Sequence[int]) -> bool:
    """Whether ``actions`` from a copy of ``env`` crash on the last of them, and not before."""
    env = copy.deepcopy(env)
    for index, action in enumerate(actions):
        _, crashed, over = step(env, action)
        if crashed or over:
            return crashed and index == len(actions) - 1
    return False


def crash_search(
    make: Callable[[], Any], policy: Policy, episodes: int, seed: int, lookback: int, horizon: int
) -> tuple[list[Crash], int]:
    """``episodes`` episodes of ``policy`` on envs from ``make`` (episode ``i`` reset with ``seed + i``), and the
    search at each crash; returns the crashes and the steps driven."""
    crashes, driven = [], 0
    for episode in range(episodes):
        env = make()
        obs, _ = env.reset(seed=seed + episode)
        base = env.unwrapped
        before: deque[tuple[Any, np.ndarray, int]] = deque(maxlen=lookback)  # (state, observation, action)
        over, t = False, 0
        while not over:
            action = policy(obs)
            before.append((copy.deepcopy(base), obs, action))
            obs, crashed, over = step(base, action)
            driven, t = driven + 1, t + 1
            if crashed:
                crashes.append(searched(episode, t, before, policy, horizon))
                break
        env.close()
    return crashes, driven


def searched(episode: int, t: int, before: deque, policy: Policy, horizon: int) -> Crash:
    """The search from each of the states kept ``before`` the crash at step ``t``."""
    replayed = replays(before[0][0], [action for _, _, action in before])
    if not replayed:
        return Crash(episode, t, False, None, None)
    for k in range(1, len(before) + 1):
        state, obs, _ = before[-k]
        found = search(state, obs, k, policy, horizon)
        if found is not None:
            return Crash(episode, t, True, k, found)
    return Crash(episode, t, True, None, None)


def summary(crashes: Sequence[Crash], episodes: int, lookback: int) -> dict[str, Any]:
    """Counts: crashes, replayed ones, and of those the ones avoidable in at most ``k`` steps, per ``k``."""
    replayed = [crash for crash in crashes if crash.replayed]
    avoidable = {
        k: sum(crash.avoided_in is not None and crash.avoided_in <= k for crash in replayed)
        for k in range(1, lookback + 1)
    }
    return {"episodes": episodes, "crashes": len(crashes), "replayed": len(replayed), "avoidable_within": avoidable}

"""Hard safety constraint: the episode ends at a threshold of unsafe events, with a penalty."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from transforms.args import AT_LEAST_ONE, NON_NEGATIVE, Optional, check
from transforms.episode import EpisodeSum

__all__ = ["SafetyTerminate"]


class SafetyTerminate(EpisodeSum):
    r"""Terminates the episode once unsafe events reach a threshold (hard-constrained PPO).

    The transform counts collisions and deviations since the start of the episode
    (entries ``count_keys``, registered in the observation and state specs, zeroed
    on reset where ``"_reset"`` is ``True``). On the step where
    :math:`n_{col} \ge C_{max}` or :math:`n_{dev} \ge D_{max}` it subtracts
    ``collision_penalty`` (:math:`\eta_{col}`) and/or ``deviation_penalty``
    (:math:`\eta_{dev}`), one for each threshold reached, from that step's reward,
    and sets both ``terminated`` and ``done``.

    ``safe_bonus`` is added once, on the last step of an episode that ends by time
    limit (``truncated`` and not ``terminated``) with no unsafe event at all, even
    below the thresholds. Put this transform after whatever sets ``truncated``.

    Args:
        max_collisions: :math:`C_{max}`, ``>= 1``.
        max_deviations: :math:`D_{max}`, ``>= 1``, or ``None`` to never terminate on
            deviations (they are still counted and still void the safe bonus).
        collision_penalty: :math:`\eta_{col}`, ``>= 0``.
        deviation_penalty: :math:`\eta_{dev}`, ``>= 0``.
        safe_bonus: reward added at a clean time-limit end, ``>= 0``.

    Keyword Args:
        reward_key, collision_key, deviation_key: entries read (and, for the reward,
            rewritten). Default to ``"reward"``, ``"collision"``, ``"deviation"``.
        done_key, terminated_key, truncated_key: the done entries. Default to
            ``"done"``, ``"terminated"``, ``"truncated"``.
        count_keys: entries for the running counts. Defaults to ``("n_col", "n_dev")``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> hard = SafetyTerminate(max_collisions=1, max_deviations=None,
        ...                        collision_penalty=10.0, safe_bonus=3.0)
        >>> root = TensorDict({"n_col": torch.zeros(3, 1, dtype=torch.int64),
        ...                    "n_dev": torch.zeros(3, 1, dtype=torch.int64)}, [3])
        >>> flag = lambda *v: torch.tensor(v).unsqueeze(-1)
        >>> step = TensorDict({
        ...     "reward": flag(0.5, 0.5, 0.5),
        ...     "collision": flag(True, False, False),
        ...     "deviation": flag(False, False, False),
        ...     "done": flag(False, False, True),
        ...     "terminated": flag(False, False, False),
        ...     "truncated": flag(False, False, True),
        ... }, [3])
        >>> out = hard._step(root, step)
        >>> out["reward"].squeeze(-1)  # crash; nothing; clean time-limit end
        tensor([-9.5000,  0.5000,  3.5000])
        >>> out["terminated"].squeeze(-1).tolist(), out["done"].squeeze(-1).tolist()
        ([True, False, False], [True, False, True])
    """

    def __init__(
        self,
        max_collisions: int,
        max_deviations: int | None = None,
        collision_penalty: float = 10.0,
        deviation_penalty: float = 10.0,
        safe_bonus: float = 0.0,
        *,
        reward_key: NestedKey = "reward",
        collision_key: NestedKey = "collision",
        deviation_key: NestedKey = "deviation",
        done_key: NestedKey = "done",
        terminated_key: NestedKey = "terminated",
        truncated_key: NestedKey = "truncated",
        count_keys: tuple[NestedKey, NestedKey] = ("n_col", "n_dev"),
    ) -> None:
        check("max_collisions", max_collisions, AT_LEAST_ONE)
        check("max_deviations", max_deviations, Optional(AT_LEAST_ONE, "null to disable"))
        for name, value in (
            ("collision_penalty", collision_penalty),
            ("deviation_penalty", deviation_penalty),
            ("safe_bonus", safe_bonus),
        ):
            check(name, value, NON_NEGATIVE)
        super().__init__([collision_key, deviation_key], list(count_keys), dtype=torch.int64, done_key=done_key)
        self.max_collisions = max_collisions
        self.max_deviations = max_deviations
        self.collision_penalty = collision_penalty
        self.deviation_penalty = deviation_penalty
        self.safe_bonus = safe_bonus
        self.reward_key = reward_key
        self.terminated_key = terminated_key
        self.truncated_key = truncated_key

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        next_tensordict = super()._step(tensordict, next_tensordict)
        n_col, n_dev = (next_tensordict.get(key) for key in self.out_keys)
        hit_col = n_col >= self.max_collisions
        hit_dev = n_dev >= self.max_deviations if self.max_deviations is not None else torch.zeros_like(hit_col)
        stop = hit_col | hit_dev

        done = next_tensordict.get(self.done_key)
        terminated = next_tensordict.get(self.terminated_key, done) | stop.reshape(done.shape)
        next_tensordict.set(self.terminated_key, terminated)
        next_tensordict.set(self.done_key, done | terminated)

        reward = next_tensordict.get(self.reward_key)
        shape = reward.shape
        penalty = self.collision_penalty * hit_col.reshape(shape) + self.deviation_penalty * hit_dev.reshape(shape)
        truncated = next_tensordict.get(self.truncated_key, torch.zeros_like(done))
        clean_end = truncated & ~terminated & (n_col == 0).reshape(done.shape) & (n_dev == 0).reshape(done.shape)
        next_tensordict.set(self.reward_key, reward - penalty + self.safe_bonus * clean_end.reshape(shape))
        return next_tensordict

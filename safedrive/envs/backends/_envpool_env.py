"""The fast backend: EnvPool's C++ port of highway-env as a natively batched TorchRL env.

EnvPool observes 5 Kinematics features per vehicle (presence, x, y, vx, vy) and reports only
``speed`` and ``crashed``. This env rebuilds what the gym backend yields from those:

- ``cos_h`` and ``sin_h``: in highway-env a vehicle's velocity is ``speed * (cos h, sin h)``, so the
  heading is the direction of the absolute velocity. The ego row holds absolute values; the other rows
  hold velocities relative to the ego, to which the ego's velocity is added back first.
- ``lateral_offset`` and off-road ``deviation``: the ego's absolute ``y`` (the ego row, de-normalised)
  against the straight road's lane centres ``0, w, 2w, ...`` (lane width ``w`` = 4 m).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from safedrive.envs.backends._envpool_config import envpool_kwargs
from safedrive.envs.highway import FEATURES, LANE_WIDTH, N_ACTIONS


def add_headings(obs5: torch.Tensor) -> torch.Tensor:
    """``[..., V, 5]`` (presence, x, y, vx, vy; ego first) -> ``[..., V, 7]`` with cos_h, sin_h appended."""
    velocity = obs5[..., 3:5].clone()
    velocity[..., 1:, :] += obs5[..., :1, 3:5]
    speed = velocity.norm(dim=-1, keepdim=True)
    heading = torch.where(speed > 0, velocity / speed.clamp_min(1e-12), torch.tensor([1.0, 0.0]))
    return torch.cat([obs5, heading * obs5[..., :1]], dim=-1)


def lane_position(obs5: torch.Tensor, lanes: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The ego's absolute ``y`` and its offset from the nearest lane centre, in metres, from ``[..., V, 5]``.

    highway-env normalises ``y`` by ``lane width * lanes`` and leaves the ego row absolute.
    """
    y = obs5[..., 0, 2] * (LANE_WIDTH * lanes)
    return y, y - LANE_WIDTH * torch.round(y / LANE_WIDTH).clamp(0, lanes - 1)


class EnvPoolHighwayEnv(EnvBase):
    """``num_envs`` EnvPool highway envs stepped by ``num_threads`` threads, with per-env partial resets.

    Yields the gym backend's entries (``observation`` flat, ``collision``, ``deviation``, ``speed``,
    ``lateral_offset``, reward and done flags), so the same transforms run on it.

    Args:
        scenario: ``"highway-v0"`` or ``"highway-fast-v0"``.
        config: a highway-env config (see :func:`envpool_kwargs` for what is honoured).
        num_envs: the batch size.
        num_threads: EnvPool worker threads.
        deviation: ``"road"`` or ``"lateral"``, as in the gym backend.
        max_lateral_offset: the ``"lateral"`` threshold, in metres.
        seed: the pool's seed (env ``i`` gets ``seed + i``).
    """

    def __init__(
        self,
        scenario: str,
        config: Mapping[str, Any],
        num_envs: int = 1,
        num_threads: int = 1,
        deviation: str = "road",
        max_lateral_offset: float = 1.0,
        seed: int = 0,
    ) -> None:
        super().__init__(batch_size=torch.Size([num_envs]), device="cpu")
        self.scenario = scenario
        self.kwargs = envpool_kwargs(scenario, config)
        self.num_envs = num_envs
        self.num_threads = num_threads
        self.deviation = deviation
        self.max_lateral_offset = max_lateral_offset
        self.lanes = int(self.kwargs.get("lanes_count", 4))
        self.vehicles = int(self.kwargs.get("observation_vehicles_count", 5))
        self._make_specs()
        self._pool = self._make_pool(seed)
        self._last: dict[str, torch.Tensor] | None = None  # the latest entries of every env

    def _make_pool(self, seed: int) -> Any:
        import envpool

        return envpool.make_gymnasium(
            self.scenario, num_envs=self.num_envs, num_threads=self.num_threads, seed=seed, **self.kwargs
        )

    def _make_specs(self) -> None:
        shape, flag = (self.num_envs, 1), dict(n=2, dtype=torch.bool)
        self.observation_spec = Composite(
            observation=Unbounded((self.num_envs, self.vehicles * len(FEATURES)), dtype=torch.float32),
            collision=Categorical(shape=shape, **flag),
            deviation=Categorical(shape=shape, **flag),
            speed=Unbounded(shape),
            lateral_offset=Unbounded(shape),
            shape=self.batch_size,
        )
        self.action_spec = Categorical(N_ACTIONS, shape=(self.num_envs,))
        self.reward_spec = Unbounded(shape)
        self.done_spec = Composite(
            done=Categorical(shape=shape, **flag),
            terminated=Categorical(shape=shape, **flag),
            truncated=Categorical(shape=shape, **flag),
            shape=self.batch_size,
        )

    def _entries(self, obs: np.ndarray, info: Mapping[str, Any]) -> dict[str, torch.Tensor]:
        obs5 = torch.from_numpy(obs)
        y, offset = lane_position(obs5, self.lanes)
        if self.deviation == "road":
            deviation = (y < -LANE_WIDTH / 2) | (y > LANE_WIDTH * (self.lanes - 0.5))
        else:
            deviation = offset.abs() > self.max_lateral_offset
        return {
            "observation": add_headings(obs5).flatten(-2, -1),
            "collision": torch.from_numpy(np.asarray(info["crashed"], dtype=bool)).unsqueeze(-1),
            "deviation": deviation.unsqueeze(-1),
            "speed": torch.from_numpy(np.asarray(info["speed"], dtype=np.float32)).unsqueeze(-1),
            "lateral_offset": offset.unsqueeze(-1),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None or self._last is None:
            ids = np.arange(self.num_envs)
        else:
            ids = reset.reshape(self.num_envs).nonzero().squeeze(-1).numpy()
        if len(ids) == 0:
            return TensorDict({**self._last, **self._no_flags()}, self.batch_size).clone()
        obs, info = self._pool.reset(ids.astype(np.int32))
        entries = self._entries(obs, info)
        if self._last is not None and len(ids) < self.num_envs:
            index = torch.from_numpy(ids)
            entries = {key: self._last[key].index_copy(0, index, value) for key, value in entries.items()}
        self._last = entries
        return TensorDict({**entries, **self._no_flags()}, self.batch_size)

    def _no_flags(self) -> dict[str, torch.Tensor]:
        return {key: torch.zeros(self.num_envs, 1, dtype=torch.bool) for key in ("done", "terminated", "truncated")}

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").numpy().astype(np.int32)
        obs, reward, terminated, truncated, info = self._pool.step(action)
        entries = self._entries(obs, info)
        terminated = torch.from_numpy(terminated).unsqueeze(-1)
        truncated = torch.from_numpy(truncated).unsqueeze(-1)
        self._last = entries
        return TensorDict(
            {
                **entries,
                "reward": torch.from_numpy(reward.astype(np.float32)).unsqueeze(-1),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            self.batch_size,
        )

    def _set_seed(self, seed: int | None) -> None:
        self._pool = self._make_pool(0 if seed is None else seed)
        self._last = None

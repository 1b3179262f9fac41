"""The floor: the pipeline's PPO in plain torch, with no TorchRL, no tensordict, no logging, no checkpoints.

    python benchmarks/floor.py --frames 35000 --seed 42

The same EnvPool highway-v0 as ``python -m safedrive.train`` (the envpool backend's keyword arguments, derived
here from ``conf/env/highway.yaml``), the same 70-value observation, networks and hyperparameters
(``conf/ppo/paper.yaml``, ``conf/model/mlp.yaml``, ``conf/backend/envpool.yaml``), and what the pipeline's TorchRL
pieces compute:

- GAE as ``torchrl.objectives.value.GAE``: recomputed by the current critic at the start of every epoch
  (once per batch with ``recompute_advantage: false``, as the pipeline),
  ``delta = r + gamma * (1 - terminated) * V(s')  - V(s)`` (the critic bootstraps a truncated episode and the
  rollout cut), and the trace cut at ``done = terminated | truncated``; the value target is ``A + V(s)``;
- the loss as ``ClipPPOLoss``: advantages standardised per minibatch (``(A - mean) / std.clamp_min(1e-6)``,
  unbiased std), the clipped surrogate, and ``critic_coeff * mean((V - target) ** 2)`` (TorchRL's ``l2`` is
  the plain squared error, with no extra 1/2);
- one Adam over both networks (fused, as the pipeline's), the grad norm clipped over all their parameters.

Prints one line: wall time and frames/s (from the start of ``main``, imports excluded), and the env return (the
unshaped episode return) of the episodes that ended in the last 5 batches, pooled, and as the mean of the
per-batch means (the pipeline's ``train/env_return`` read over its last 5 batches).
"""

from __future__ import annotations

import argparse
import itertools
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import envpool
import numpy as np
import torch
from omegaconf import OmegaConf
from torch import nn
from torch.distributions import Categorical

CONF = Path(__file__).resolve().parents[1] / "conf"
FEATURES = ["presence", "x", "y", "vx", "vy", "cos_h", "sin_h"]
ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
LAST_BATCHES = 5
# highway-env config keys that EnvPool takes under the same name (safedrive.envs.backends.envpool.pool_keywords).
SAME_KEYS = {
    "lanes_count",
    "vehicles_count",
    "vehicles_density",
    "duration",
    "collision_reward",
    "right_lane_reward",
    "high_speed_reward",
    "lane_change_reward",
    "offroad_terminal",
    "normalize_reward",
    "simulation_frequency",
    "policy_frequency",
    "ego_spacing",
    "initial_lane_id",
}


@dataclass(frozen=True)
class Hyper:
    """The PPO keys of ``conf/ppo/paper.yaml`` that the floor implements."""

    total_frames: int
    frames_per_batch: int
    minibatch_size: int
    num_epochs: int
    lr: float
    gamma: float
    gae_lambda: float
    clip_epsilon: float
    critic_coeff: float
    max_grad_norm: float
    recompute_advantage: bool


def envpool_kwargs(config: Mapping[str, Any]) -> dict[str, Any]:
    """A highway-env ``config`` as EnvPool keywords, mapped as the pipeline's envpool backend maps it."""
    kwargs: dict[str, Any] = {}
    for key, value in config.items():
        if key in SAME_KEYS:
            kwargs[key] = -1 if key == "initial_lane_id" and value is None else value
        elif key == "reward_speed_range":
            kwargs["reward_speed_low"], kwargs["reward_speed_high"] = (float(v) for v in value)
        elif key == "observation":
            kinematics = value.get("type") == "Kinematics" and list(value.get("features", FEATURES)) == FEATURES
            if not kinematics or set(value) - {"type", "features", "vehicles_count"}:
                raise SystemExit(f"error: env.config.observation={value} is not the floor's Kinematics observation")
            kwargs["observation_vehicles_count"] = value.get("vehicles_count", 5)
        elif key == "action":
            if dict(value) != {"type": "DiscreteMetaAction"}:
                raise SystemExit(f"error: env.config.action={value} is not DiscreteMetaAction")
        else:
            raise SystemExit(f"error: env.config.{key} has no EnvPool keyword")
    if "duration" in kwargs:
        kwargs["max_episode_steps"] = int(kwargs["duration"])
    return kwargs


def load_config(frames: int) -> tuple[str, dict[str, Any], dict[str, Any], dict[str, Any], Hyper]:
    """The env id, EnvPool keywords, backend and model groups, and PPO hyperparameters from ``conf/``."""
    env, backend, model, ppo = (
        OmegaConf.to_container(OmegaConf.load(CONF / name), resolve=True)
        for name in ("env/highway.yaml", "backend/envpool.yaml", "model/mlp.yaml", "ppo/paper.yaml")
    )
    if ppo["loss_critic_type"] != "l2" or not ppo["normalize_advantage"] or ppo["entropy_coeff"] != 0:
        raise SystemExit("error: the floor implements an l2 critic, normalised advantages and no entropy bonus")
    hyper = Hyper(**{**{key: ppo[key] for key in Hyper.__dataclass_fields__}, "total_frames": frames})
    return env["id"], envpool_kwargs(env["config"]), backend, model, hyper


def observe(obs5: np.ndarray) -> torch.Tensor:
    """``[N, V, 5]`` (presence, x, y, vx, vy; ego first) -> ``[N, V * 7]`` with cos_h, sin_h rebuilt.

    In highway-env a vehicle's velocity is ``speed * (cos h, sin h)``; the other rows are relative to the ego,
    whose velocity is added back first. A vehicle at rest gets heading (1, 0); absent rows get zeros.
    """
    obs = torch.from_numpy(obs5)
    velocity = obs[..., 3:5].clone()
    velocity[:, 1:] += obs[:, :1, 3:5]
    speed = velocity.norm(dim=-1, keepdim=True)
    heading = torch.where(speed > 0, velocity / speed.clamp_min(1e-12), torch.tensor([1.0, 0.0]))
    return torch.cat([obs, heading * obs[..., :1]], dim=-1).flatten(1)


def mlp(n_in: int, hidden: list[int], n_out: int, activation: type[nn.Module]) -> nn.Sequential:
    """Linear layers with torch's default init, an activation between them (as ``torchrl.modules.MLP``)."""
    sizes = [n_in, *hidden]
    layers: list[nn.Module] = []
    for a, b in itertools.pairwise(sizes):
        layers += [nn.Linear(a, b), activation()]
    return nn.Sequential(*layers, nn.Linear(sizes[-1], n_out))


@dataclass
class Rollout:
    """One batch, each entry ``[num_envs, steps, ...]`` (time second, as the pipeline's collector stacks it)."""

    obs: torch.Tensor
    next_obs: torch.Tensor
    action: torch.Tensor
    log_prob: torch.Tensor
    reward: torch.Tensor
    terminated: torch.Tensor
    done: torch.Tensor


class Runner:
    """Steps the pool with the policy; done envs are reset at once (per-env resets), episodes carry over."""

    def __init__(self, pool: Any, num_envs: int) -> None:
        self.pool = pool
        self.num_envs = num_envs
        self.obs = observe(pool.reset()[0])
        self.episode_return = np.zeros(num_envs)

    def collect(self, actor: nn.Module, steps: int) -> tuple[Rollout, list[float]]:
        """``steps`` steps of every env; also the env returns of the episodes that ended."""
        columns: dict[str, list[torch.Tensor]] = {key: [] for key in Rollout.__dataclass_fields__}
        ended: list[float] = []
        for _ in range(steps):
            with torch.no_grad():
                dist = Categorical(logits=actor(self.obs))
                action = dist.sample()
            obs5, reward, terminated, truncated, _ = self.pool.step(action.numpy().astype(np.int32))
            done = terminated | truncated
            next_obs = observe(obs5)
            step = dict(obs=self.obs, next_obs=next_obs, action=action, log_prob=dist.log_prob(action))
            step |= dict(reward=torch.from_numpy(reward.astype(np.float32)))
            step |= dict(terminated=torch.from_numpy(terminated), done=torch.from_numpy(done))
            for key, value in step.items():
                columns[key].append(value)
            self.episode_return += reward
            self.obs = next_obs
            if done.any():
                ids = np.nonzero(done)[0]
                ended += self.episode_return[ids].tolist()
                self.episode_return[ids] = 0.0
                self.obs = next_obs.clone()
                self.obs[torch.from_numpy(ids)] = observe(self.pool.reset(ids.astype(np.int32))[0])
        return Rollout(**{key: torch.stack(values, dim=1) for key, values in columns.items()}), ended


def gae(batch: Rollout, critic: nn.Module, gamma: float, lmbda: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and value targets, ``[num_envs, steps]``, as TorchRL's GAE computes them."""
    with torch.no_grad():
        value = critic(batch.obs).squeeze(-1)
        next_value = critic(batch.next_obs).squeeze(-1)
    delta = batch.reward + gamma * (~batch.terminated) * next_value - value
    discount = gamma * lmbda * (~batch.done)
    advantage = torch.empty_like(delta)
    running = torch.zeros_like(delta[:, 0])
    for t in reversed(range(delta.shape[1])):
        running = delta[:, t] + discount[:, t] * running
        advantage[:, t] = running
    return advantage, advantage + value


def update(batch: Rollout, actor: nn.Module, critic: nn.Module, optimizer: torch.optim.Optimizer, hp: Hyper) -> None:
    """``num_epochs`` passes of shuffled minibatches; advantages at the start of each pass (or of the first)."""
    obs, action, old_log_prob = batch.obs.flatten(0, 1), batch.action.flatten(), batch.log_prob.flatten()
    params = [*actor.parameters(), *critic.parameters()]
    low, high = 1 - hp.clip_epsilon, 1 + hp.clip_epsilon
    for epoch in range(hp.num_epochs):
        if epoch == 0 or hp.recompute_advantage:
            advantage, target = (x.flatten() for x in gae(batch, critic, hp.gamma, hp.gae_lambda))
        for index in torch.randperm(obs.shape[0]).split(hp.minibatch_size):
            adv = advantage[index]
            adv = (adv - adv.mean()) / adv.std().clamp_min(1e-6)
            log_prob = Categorical(logits=actor(obs[index])).log_prob(action[index])
            ratio = (log_prob - old_log_prob[index]).exp()
            policy_loss = -torch.min(ratio * adv, ratio.clamp(low, high) * adv).mean()
            value_loss = hp.critic_coeff * (critic(obs[index]).squeeze(-1) - target[index]).pow(2).mean()
            optimizer.zero_grad()
            (policy_loss + value_loss).backward()
            nn.utils.clip_grad_norm_(params, hp.max_grad_norm, foreach=True)
            optimizer.step()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=35_000, help="total frames, rounded up to whole batches")
    parser.add_argument("--seed", type=int, default=42)
    args = parser.parse_args()
    start = time.perf_counter()
    torch.set_num_threads(1)
    torch.distributions.Distribution.set_default_validate_args(False)  # as TorchRL sets it on import
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)

    scenario, kwargs, backend, model, hp = load_config(args.frames)
    num_envs = backend["num_envs"]
    threads = min(backend["num_threads"], len(os.sched_getaffinity(0)))
    pool = envpool.make_gymnasium(scenario, num_envs=num_envs, num_threads=threads, seed=args.seed, **kwargs)
    n_obs, n_actions = kwargs.get("observation_vehicles_count", 5) * len(FEATURES), pool.action_space.n
    activation = ACTIVATIONS[model["activation"]]
    actor = mlp(n_obs, model["hidden_sizes"], n_actions, activation)
    critic = mlp(n_obs, model["hidden_sizes"], 1, activation)
    optimizer = torch.optim.Adam([*actor.parameters(), *critic.parameters()], lr=hp.lr, fused=True)

    runner = Runner(pool, num_envs)
    batches = -(-hp.total_frames // hp.frames_per_batch)
    returns: list[list[float]] = []
    for _ in range(batches):
        batch, ended = runner.collect(actor, hp.frames_per_batch // num_envs)
        returns.append(ended)
        update(batch, actor, critic, optimizer, hp)
    wall = time.perf_counter() - start

    frames = batches * hp.frames_per_batch
    last = returns[-LAST_BATCHES:]
    pooled = [r for ended in last for r in ended]
    batch_means = [float(np.mean(ended)) for ended in last if ended]
    print(
        f"floor: {frames} frames in {wall:.1f} s ({frames / wall:.0f} frames/s); env return over the last "
        f"{len(last)} batches {np.mean(pooled):.1f} ({len(pooled)} episodes; mean of batch means "
        f"{np.mean(batch_means):.1f})"
    )


if __name__ == "__main__":
    main()

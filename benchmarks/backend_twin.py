"""Why EnvPool crashes less than stock highway-env: the same start states, stepped on both.

    python benchmarks/backend_twin.py                         # 40 episodes of constant SLOWER, 2 processes
    python benchmarks/backend_twin.py --episodes 4 --workers 1   # a quick check of the harness

For episode ``k``, a one-env EnvPool pool seeded ``seed + k`` is reset, and its start state (every
vehicle's position, heading, speed, target lane and speed, lane-change timer and IDM exponent, read
with EnvPool's ``debug_states``) is copied into a stock highway-env env with the same config (Table 1's,
``conf/env``). Both are stepped with the same constant meta-action until the episode ends, and after each
step every vehicle's position and speed are compared.

A stock twin whose vehicles part from EnvPool's by more than 1e-3 is stepped once more, from the same start
state, with EnvPool's tie-break for the other vehicles' lane changes: where MOBIL accepts both side lanes,
EnvPool takes the left one (it returns at the first accepted lane) and stock highway-env the right one (its
loop keeps the last). If that twin then matches EnvPool to the end, the tie-break was the only difference.

Prints, over the episodes: each backend's crash rate, the paired difference (stock minus EnvPool, a 95% t
interval over episodes), and how many twins matched EnvPool, diverged, and matched with EnvPool's tie-break.
Stock highway-v0 steps at about 1.8 steps/s per core here, so 40 episodes take about 15 minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import multiprocessing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf

from safedrive.analysis.stats import mean_ci
from safedrive.config.cli import composed
from safedrive.envs.backends._envpool_config import envpool_kwargs
from safedrive.envs.highway import META_ACTIONS

TOLERANCE = 1e-3


@dataclass(frozen=True)
class Ending:
    """How one backend's episode ended: the step, whether the ego crashed, and the first step at which
    its vehicles parted from EnvPool's (``None``: never)."""

    steps: int
    crashed: bool
    parted: int | None = None


def envpool_tie_break(policy: Any) -> Any:
    """``IDMVehicle.change_lane_policy`` deciding ties as EnvPool does (the left lane).

    Stock highway-env keeps the last side lane that MOBIL accepts, of ``side_lanes`` = [left, right];
    with the order reversed for the call, the last accepted is the left one, EnvPool's first.
    """

    def decide(vehicle: Any) -> None:
        network = vehicle.road.network
        side_lanes = network.side_lanes
        network.side_lanes = lambda lane_index: side_lanes(lane_index)[::-1]
        try:
            policy(vehicle)
        finally:
            del network.side_lanes  # the class's method again

    return decide


def twin_vehicles(road: Any, state: Any) -> list[Any]:
    """Stock vehicles in EnvPool's start ``state``: the ego (an MDPVehicle) first, then IDM vehicles."""
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.controller import MDPVehicle

    vehicles = []
    for i, s in enumerate(state.vehicles):
        lane = (s.target_lane_from, s.target_lane_to, int(s.target_lane_index))
        common = dict(heading=s.heading, speed=s.speed, target_lane_index=lane, target_speed=s.target_speed)
        if i == 0:
            vehicles.append(MDPVehicle(road, np.array([s.x, s.y]), **common))
        else:
            vehicle = IDMVehicle(road, np.array([s.x, s.y]), timer=s.timer, **common)
            vehicle.DELTA = s.idm_delta
            vehicles.append(vehicle)
    return vehicles


def stock_twin(env: Any, state: Any, seed: int) -> None:
    """Resets the stock ``env`` and puts EnvPool's start ``state`` on its road."""
    env.reset(seed=seed)
    world = env.unwrapped
    world.road.vehicles = twin_vehicles(world.road, state)
    ego = world.road.vehicles[0]
    world.controlled_vehicles = [ego]
    world.action_type.controlled_vehicle = ego
    world.observation_type.observer_vehicle = ego


def parted(pool: Any, road: Any) -> bool:
    vehicles = pool.debug_states([0])[0].vehicles
    gaps = [
        max(abs(a.x - b.position[0]), abs(a.y - b.position[1]), abs(a.speed - b.speed))
        for a, b in zip(vehicles, road.vehicles, strict=True)
    ]
    return max(gaps) > TOLERANCE


def play(
    kwargs: Mapping[str, Any], config: Mapping[str, Any], seed: int, action: int, tie_break: bool
) -> tuple[Ending, Ending]:
    """One episode from the pool seeded ``seed``: (EnvPool's ending, the stock twin's)."""
    import envpool
    import gymnasium
    import highway_env  # noqa: F401  (registers highway-v0)
    from highway_env.vehicle.behavior import IDMVehicle

    stock_policy = IDMVehicle.change_lane_policy
    if tie_break:
        IDMVehicle.change_lane_policy = envpool_tie_break(stock_policy)
    try:
        pool = envpool.make_gymnasium("highway-v0", num_envs=1, num_threads=1, seed=seed, **kwargs)
        pool.reset()
        env = gymnasium.make("highway-v0", config=dict(config))
        stock_twin(env, pool.debug_states([0])[0], seed)
        ends: dict[str, Ending] = {}
        first_parted = None
        for step in range(1, int(kwargs["max_episode_steps"]) + 1):
            if "envpool" not in ends:
                _, _, terminated, truncated, info = pool.step(np.array([action], dtype=np.int32))
                if terminated[0] or truncated[0]:
                    ends["envpool"] = Ending(step, bool(info["crashed"][0]))
            if "stock" not in ends:
                _, _, done, cut, info = env.step(action)
                if done or cut:
                    ends["stock"] = Ending(step, bool(info["crashed"]))
            if first_parted is None and not ends and parted(pool, env.unwrapped.road):
                first_parted = step
            if len(ends) == 2:
                break
        if first_parted is None and ends["stock"] != ends["envpool"]:
            first_parted = ends["stock"].steps
        env.close()
        return ends["envpool"], Ending(ends["stock"].steps, ends["stock"].crashed, first_parted)
    finally:
        IDMVehicle.change_lane_policy = stock_policy


def episode(job: tuple[dict, dict, int, int]) -> dict[str, Any]:
    """EnvPool and its stock twin; where they part, the twin again with EnvPool's tie-break."""
    kwargs, config, seed, action = job
    pool, stock = play(kwargs, config, seed, action, tie_break=False)
    row = {"seed": seed, "envpool": pool, "stock": stock, "tie_break": None}
    if stock.parted is not None:
        row["tie_break"] = play(kwargs, config, seed, action, tie_break=True)[1]
    return row


def summary(rows: list[dict[str, Any]]) -> str:
    crashed = {b: torch.tensor([float(r[b].crashed) for r in rows], dtype=torch.float64) for b in ("envpool", "stock")}
    difference = crashed["stock"] - crashed["envpool"]
    diverged = [r for r in rows if r["stock"].parted is not None]
    steps = sorted(r["stock"].parted for r in diverged)
    fixed = [r for r in diverged if r["tie_break"].parted is None]
    lines = [f"{len(rows)} episodes, pool seeds {rows[0]['seed']} to {rows[-1]['seed']}"]
    for name, values in (*crashed.items(), ("stock - envpool", difference)):
        mean, low, high = mean_ci(values)
        lines.append(f"crash rate, {name}: {mean:.3f} [{low:.3f}, {high:.3f}]")
    lines += [
        f"only stock crashed: {int((difference > 0).sum())} episodes; only envpool: {int((difference < 0).sum())}",
        f"stock twins equal to envpool to the end: {len(rows) - len(diverged)}",
        f"stock twins that parted from envpool: {len(diverged)}, at steps {steps}",
        f"of those, equal to envpool with envpool's tie-break: {len(fixed)}",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=1000, help="the first pool's seed (episode k: seed + k)")
    parser.add_argument("--policy", default="slower", choices=sorted(META_ACTIONS))
    parser.add_argument("--workers", type=int, default=2, help="processes, one episode at a time each")
    args = parser.parse_args()
    env = OmegaConf.to_container(composed(["backend=gym"]).env, resolve=True)
    config = dict(env["config"])
    kwargs = envpool_kwargs("highway-v0", config)
    jobs = [(kwargs, config, args.seed + k, META_ACTIONS[args.policy]) for k in range(args.episodes)]
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        rows = []
        for row in pool.imap(episode, jobs):
            rows.append(row)
            tie = row["tie_break"]
            print(f"seed {row['seed']}: envpool {row['envpool']}, stock {row['stock']}, tie-break {tie}", flush=True)
    print(f"\nconstant {args.policy.upper()}, {summary(rows)}")


if __name__ == "__main__":
    main()

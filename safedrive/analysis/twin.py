"""Backend twins: one EnvPool episode and a stock highway-env episode started from the same state, stepped side by side.

For pool seed ``s``, a one-env EnvPool pool seeded ``s`` is reset, and its start state (every vehicle's position,
heading, speed, target lane and speed, lane-change timer and IDM exponent, read with EnvPool's ``debug_states``) is
copied into a stock highway-env env of the same config. At each step, each backend's own observation (in the flat
format the training env gives) goes through the policy, and each backend takes its own action; then every vehicle's
position and speed are compared. The first step at which the twins part is a :class:`Parting`, with one of
:data:`CAUSES`.

Where the vehicles part, the stock twin is played again from the same start with EnvPool's tie-break for the traffic
cars' lane changes (:func:`envpool_tie_break`). If that twin gets past the step, the tie-break was the difference.
"""

from __future__ import annotations

import contextlib
import multiprocessing
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from safedrive.analysis.stats import mean_ci
from safedrive.config.checkpoint import CHECKPOINT, load_checkpoint
from safedrive.envs.backends.envpool import raw_pool
from safedrive.envs.highway import ACTION_NAMES, FEATURES
from safedrive.policies.reference import GreedyPolicy, load_actor, policy_shape
from safedrive.policies.teacher import Teacher

TOLERANCE = 1e-3  # m and m/s: the largest gap in any vehicle's x, y or speed at which two twins still match
CAUSES = {
    "actions": "the policy chose a different meta-action on the two observations; the vehicles still matched",
    "tie-break": "a traffic car's MOBIL lane change tied between left and right; EnvPool's tie-break matches",
    "lane change": "a vehicle's target lane differs, and EnvPool's tie-break does not remove it",
    "drift": "the vehicles part with the same target lanes and speeds: numeric drift past the tolerance",
    "ending": "the episodes end differently (a crash, or its step) while the vehicles still matched",
}
Policy = Callable[[torch.Tensor], Any]  # a flat observation [7 V] -> a meta-action index (int or a 0-d tensor)


@dataclass(frozen=True)
class Ending:
    """How one backend's episode ended: its last step, and whether the ego crashed."""

    steps: int
    crashed: bool


@dataclass(frozen=True)
class Parting:
    """The first difference between two twins: the step (1 = the first action's), a key of :data:`CAUSES`, and
    what differed."""

    step: int
    cause: str
    detail: str


@dataclass(frozen=True)
class Twin:
    """One pair of episodes: each backend's ending, where they parted (``None``: never), EnvPool's actions, and the
    largest gap between the two observations that the policy got before the twins parted (normalised units)."""

    envpool: Ending
    stock: Ending
    parting: Parting | None
    actions: tuple[int, ...] = ()
    observation_gap: float = 0.0


@dataclass
class TwinEpisode:
    """Pool seed ``seed``'s twins: the plain one, and where its vehicles parted, the one with EnvPool's tie-break."""

    seed: int
    plain: Twin
    tie_break: Twin | None = None
    partings: list[Parting] = field(default_factory=list)  # the first difference, then any left after the tie-break

    @property
    def matched(self) -> bool:
        """Whether the twins matched to the end, with EnvPool's tie-break where they needed it."""
        return (self.plain if self.tie_break is None else self.tie_break).parting is None

    @property
    def lane_changes(self) -> int:
        """The lane-change actions (LANE_LEFT, LANE_RIGHT) that the policy took on EnvPool."""
        return sum(ACTION_NAMES[action].startswith("LANE_") for action in self.plain.actions)

    @property
    def stock(self) -> Ending:
        """The stock twin's ending, with EnvPool's tie-break where its vehicles parted."""
        return (self.plain if self.tie_break is None else self.tie_break).stock

    def line(self) -> str:
        """One line: each backend's ending and the partings, with their step and cause."""
        head = f"seed {self.seed}: lane changes {self.lane_changes}; envpool {_ending(self.plain.envpool)}"
        head += f", stock {_ending(self.plain.stock)}"
        if self.tie_break is not None:
            head += f", stock with envpool's tie-break {_ending(self.tie_break.stock)}"
        parts = "".join(f"; parted at step {p.step}: {p.cause} ({p.detail})" for p in self.partings)
        if not parts:
            return f"{head}; equal to the end"
        return head + parts + ("; with envpool's tie-break, equal to the end" if self.matched else "")


def _ending(ending: Ending) -> str:
    return f"{ending.steps} steps{', crashed' if ending.crashed else ''}"


def reference_policy(name: str, lanes_count: int, **teacher: Any) -> Teacher:
    """A constant meta-action (``slower`` ...: the Teacher with no shield and no early change), ``rule`` (the
    hand-written rule) or ``teacher`` (:class:`~safedrive.policies.teacher.Teacher` of the keywords ``teacher``,
    constant ``slower`` unless given; behind the shield with ``shield`` or ``last_ttc``, as ``safedrive.evaluate``
    builds it)."""
    keys = {key: value for key, value in teacher.items() if value is not None}
    if name == "rule":
        return Teacher(lanes_count, None, shield=bool(keys.get("shield")), ttc=keys.get("ttc", 8.0))
    if name == "teacher":
        keys["shield"] = bool(keys.get("shield")) or keys.get("last_ttc") is not None
        return Teacher(lanes_count, **{"constant": "slower", **keys})
    return Teacher(lanes_count, name, shield=False)


def trained_policy(path: Path) -> tuple[GreedyPolicy, dict[str, Any]]:
    """A run's (or a ``checkpoint.pt``'s) actor alone, greedy, and the env config it was trained on."""
    state = load_checkpoint(path / CHECKPOINT if path.is_dir() else path)
    return GreedyPolicy(load_actor(state, *policy_shape(state))), state["config"]["env"]


@contextlib.contextmanager
def tie_break(enabled: bool) -> Iterator[None]:
    """Stock highway-env's traffic cars decide MOBIL ties as EnvPool does, while inside (if ``enabled``)."""
    from highway_env.vehicle.behavior import IDMVehicle

    stock_policy = IDMVehicle.change_lane_policy
    if enabled:
        IDMVehicle.change_lane_policy = envpool_tie_break(stock_policy)
    try:
        yield
    finally:
        IDMVehicle.change_lane_policy = stock_policy


def envpool_tie_break(policy: Callable[[Any], None]) -> Callable[[Any], None]:
    """``IDMVehicle.change_lane_policy`` deciding ties as EnvPool does (the left lane).

    Where MOBIL accepts both side lanes, EnvPool takes the left one (it returns at the first accepted lane), and
    stock highway-env the right one (its loop over ``side_lanes`` = [left, right] keeps the last). With the order
    reversed for the call, the last accepted is the left one, EnvPool's first.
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


def stock_twin(config: Mapping[str, Any], state: Any, seed: int) -> Any:
    """A stock highway-v0 env of ``config``, reset, with EnvPool's start ``state`` on its road."""
    import gymnasium
    import highway_env  # noqa: F401  (registers highway-v0)

    from safedrive.envs.backends.gym import restore_stock_traffic

    restore_stock_traffic()  # as no intersection-v0 left it
    env = gymnasium.make("highway-v0", config=dict(config))
    env.reset(seed=seed)
    world = env.unwrapped
    world.road.vehicles = twin_vehicles(world.road, state)
    ego = world.road.vehicles[0]
    world.controlled_vehicles = [ego]
    world.action_type.controlled_vehicle = ego
    world.observation_type.observer_vehicle = ego
    return env


def vehicle_gap(states: Any, road: Any) -> tuple[float, str]:
    """The largest gap between EnvPool's vehicles and stock's in x, y or speed, and where it is."""
    gaps = []
    for i, (a, b) in enumerate(zip(states, road.vehicles, strict=True)):
        for name, ours, theirs in (("x", a.x, b.position[0]), ("y", a.y, b.position[1]), ("speed", a.speed, b.speed)):
            gaps.append((abs(ours - theirs), i, name, a, b))
    gap, i, name, a, b = max(gaps, key=lambda g: g[0])
    where = "the ego" if i == 0 else f"vehicle {i}"
    lanes = f"target lanes {int(a.target_lane_index)} / {b.target_lane_index[2]}"
    return gap, f"{where}'s {name} by {gap:.3g}; {lanes}, target speeds {a.target_speed:.3g} / {b.target_speed:.3g}"


def vehicle_cause(states: Any, road: Any) -> str:
    """``lane change`` where some vehicle's target lane differs between the backends, else ``drift``."""
    for a, b in zip(states, road.vehicles, strict=True):
        if int(a.target_lane_index) != b.target_lane_index[2]:
            return "lane change"
    return "drift"


def observation_gap(envpool: torch.Tensor, stock: torch.Tensor) -> str:
    """Where two flat observations differ most: the vehicle row, the feature and the gap."""
    gaps = (envpool - stock).abs().reshape(-1, len(FEATURES))
    index = int(gaps.argmax())
    row, feature = divmod(index, len(FEATURES))
    return f"observations differ by {float(gaps.max()):.3g} at row {row}, {FEATURES[feature]}"


def play(config: Mapping[str, Any], seed: int, policy: Policy, tie_breaks: bool = False) -> Twin:
    """Pool seed ``seed``'s EnvPool episode and its stock twin under ``policy``, with EnvPool's tie-break in stock
    if ``tie_breaks``."""
    with tie_break(tie_breaks):
        pool, to_observation = raw_pool("highway-v0", config, seed)
        raw, _ = pool.reset()
        env = stock_twin(config, pool.debug_states([0])[0], seed)
        try:
            return _step_twins(pool, to_observation, raw, env, int(config["duration"]), policy)
        finally:
            env.close()
            pool.close()


def _step_twins(
    pool: Any,
    to_observation: Callable[[np.ndarray], torch.Tensor],
    raw: np.ndarray,
    env: Any,
    steps: int,
    policy: Policy,
) -> Twin:
    """Steps EnvPool's ``pool`` (from its observation ``raw``) and the stock ``env`` until both end."""
    observation = {"envpool": to_observation(raw)[0], "stock": _flat(env.unwrapped.observation_type.observe())}
    ends: dict[str, Ending] = {}
    parting, actions, seen = None, [], 0.0
    for step in range(1, steps + 1):
        if parting is None and not ends:
            seen = max(seen, float((observation["envpool"] - observation["stock"]).abs().max()))
        action = {name: int(policy(obs)) for name, obs in observation.items() if name not in ends}
        if parting is None and len(action) == 2 and action["envpool"] != action["stock"]:
            chosen = f"envpool {ACTION_NAMES[action['envpool']]}, stock {ACTION_NAMES[action['stock']]}"
            parting = Parting(
                step, "actions", f"{chosen}; {observation_gap(observation['envpool'], observation['stock'])}"
            )
        stepped = set(action)
        if "envpool" in action:
            actions.append(action["envpool"])
            raw, _, terminated, truncated, info = pool.step(np.array([action["envpool"]], dtype=np.int32))
            observation["envpool"] = to_observation(raw)[0]
            if terminated[0] or truncated[0]:
                ends["envpool"] = Ending(step, bool(info["crashed"][0]))
        if "stock" in action:
            obs, _, done, cut, info = env.step(action["stock"])
            observation["stock"] = _flat(obs)
            if done or cut:
                ends["stock"] = Ending(step, bool(info["crashed"]))
        if parting is None and len(stepped) == 2:
            parting = _compare(step, pool, env.unwrapped.road, ends)
        if len(ends) == 2:
            break
    return Twin(ends["envpool"], ends["stock"], parting, tuple(actions), seen)


def _compare(step: int, pool: Any, road: Any, ends: Mapping[str, Ending]) -> Parting | None:
    """The parting after a step that both backends took: their endings differ, or their vehicles."""
    states = pool.debug_states([0])[0].vehicles
    gap, where = vehicle_gap(states, road)
    if ends.get("envpool") != ends.get("stock"):
        said = {name: _ending(ends[name]) if name in ends else "running" for name in ("envpool", "stock")}
        return Parting(step, "ending", f"envpool {said['envpool']}, stock {said['stock']}; largest gap: {where}")
    if ends or gap <= TOLERANCE:
        return None
    return Parting(step, vehicle_cause(states, road), where)


def _flat(observation: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(observation, dtype=np.float32)).flatten()


def twin_episode(config: Mapping[str, Any], seed: int, policy: Policy) -> TwinEpisode:
    """Pool seed ``seed``'s twins; where the vehicles part, again with EnvPool's tie-break in stock."""
    plain = play(config, seed, policy)
    episode = TwinEpisode(seed, plain)
    if plain.parting is None:
        return episode
    episode.partings.append(plain.parting)
    if plain.parting.cause not in ("lane change", "drift"):
        return episode
    episode.tie_break = tied = play(config, seed, policy, tie_breaks=True)
    if tied.parting is None or tied.parting.step > plain.parting.step:
        episode.partings[0] = Parting(plain.parting.step, "tie-break", plain.parting.detail)
        if tied.parting is not None:
            episode.partings.append(tied.parting)
    return episode


def twin_episodes(
    config: Mapping[str, Any], seeds: Sequence[int], policy: Policy, workers: int = 1
) -> Iterator[TwinEpisode]:
    """:func:`twin_episode` for each pool seed, in order, in this process (``workers=1``) or in ``workers``
    spawned processes (``policy`` must then pickle)."""
    jobs = [(dict(config), seed, policy) for seed in seeds]
    if workers == 1:
        yield from (_job(job) for job in jobs)
        return
    with multiprocessing.get_context("spawn").Pool(workers) as processes:
        yield from processes.imap(_job, jobs)


def _job(job: tuple[dict[str, Any], int, Policy]) -> TwinEpisode:
    torch.set_num_threads(1)
    return twin_episode(*job)


def summary(episodes: Sequence[TwinEpisode]) -> str:
    """Each backend's crash rate, the paired difference (stock minus EnvPool, a 95% t interval over episodes), the
    twins equal to the end, and those that parted, with their step and cause, and the counts per cause."""
    crashed = {
        "envpool": [e.plain.envpool.crashed for e in episodes],
        "stock": [e.plain.stock.crashed for e in episodes],
        "stock with envpool's tie-break": [e.stock.crashed for e in episodes],
    }
    crashed = {name: torch.tensor(values, dtype=torch.float64) for name, values in crashed.items()}
    difference = crashed["stock"] - crashed["envpool"]
    changes = [e.lane_changes for e in episodes]
    gaps = [twin.observation_gap for e in episodes for twin in (e.plain, e.tie_break) if twin is not None]
    lines = [
        f"{len(episodes)} episodes, pool seeds {episodes[0].seed} to {episodes[-1].seed}",
        f"lane changes on envpool: {sum(changes)} in all, in {sum(c > 0 for c in changes)} episodes",
    ]
    for name, values in (*crashed.items(), ("stock - envpool", difference)):
        mean, low, high = mean_ci(values)
        lines.append(f"crash rate, {name}: {mean:.3f} [{low:.3f}, {high:.3f}]")
    parted = [e for e in episodes if e.partings]
    lines += [
        f"only stock crashed: {int((difference > 0).sum())} episodes; only envpool: {int((difference < 0).sum())}",
        f"twins equal to the end: {len(episodes) - len(parted)} of {len(episodes)}",
        f"twins that parted: {len(parted)} of {len(episodes)}"
        + "".join(
            f"\n  seed {e.seed}: " + ", then ".join(f"{p.cause} at step {p.step}" for p in e.partings) for e in parted
        ),
        f"  of those, equal to the end with envpool's tie-break: {sum(e.matched for e in parted)}",
        f"largest gap between the two observations before the twins parted: {max(gaps):.3g} (normalised units)",
    ]
    for label, index in (("first difference", 0), ("after envpool's tie-break", 1)):
        counts = Counter(e.partings[index].cause for e in parted if len(e.partings) > index)
        lines.append(f"{label}, by cause: " + (", ".join(f"{c} {counts[c]}" for c in CAUSES if counts[c]) or "none"))
    return "\n".join(lines)

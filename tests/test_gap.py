"""The crossing's gap-acceptance rule and shield (``safedrive.policies.gap``, ``variant=gap_shield``): the ego's route
by hand from highway-env's geometry, the rule's choice on hand-placed vehicles (times and distances computed here),
the shield's replacements, the config's refusals, and on the real ``intersection-v0`` a crossing vehicle that
constant FASTER runs into and the rule lets pass."""

from __future__ import annotations

import math

import gymnasium as gym
import highway_env  # noqa: F401  (registers intersection-v0)
import pytest
import torch
from conftest import assert_one_line_error, compose_cfg
from highway_env.vehicle.kinematics import Vehicle
from omegaconf import OmegaConf

from safedrive.config.schema import check_config
from safedrive.policies.gap import FASTER, IDLE, SLOWER, GapRule, GapShield, route

GYM = ["backend=gym", "backend.num_workers=1", "env=intersection"]


def observation(*vehicles: tuple[float, float, float, float]) -> torch.Tensor:
    """A flat normalised observation of 15 rows: the ego first, each vehicle ``(x, y, vx, vy)`` in m and m/s, heading
    along its velocity."""
    rows = torch.zeros(15, 7)
    for row, (x, y, vx, vy) in enumerate(vehicles):
        speed = math.hypot(vx, vy)
        heading = (vx / speed, vy / speed) if speed else (1.0, 0.0)
        rows[row] = torch.tensor([1.0, x / 100, y / 100, vx / 20, vy / 20, *heading])
    return rows.flatten()


# The ego 19 m short of the crossing (route index 162: 81 m along), at 9 m/s, towards the centre.
EGO = (2.0, 30.0, 0.0, -9.0)
# The left turn (radius 13 m about (-11, 11)) crosses y = 2 at asin(9/13) = 0.764 rad, 9.93 m into the turn:
# the ego is there after (19 + 9.93) / 9 = 3.21 s. An eastbound vehicle on y = 2 at 9 m/s meets it from x = -30.5.
MEETING_X = -11.0 + math.sqrt(13.0**2 - 9.0**2) - 9.0 * (19.0 + 13.0 * math.asin(9.0 / 13.0)) / 9.0


def test_the_routes_follow_highway_envs_lanes():
    left, straight, right = route("o1"), route("o2"), route("o3")
    assert left[0].tolist() == [2.0, 111.0] and left[199].tolist() == [2.0, 11.5]  # the approach, every 0.5 m
    turn = left[200:241]  # a quarter circle of radius 13 about (-11, 11): 20.4 m
    assert torch.allclose((turn - torch.tensor([-11.0, 11.0])).norm(dim=-1), torch.tensor(13.0))
    assert torch.allclose(left[241], torch.tensor([-11.0, -2.0]), atol=1e-4) and left[-1].tolist() == [-111.0, -2.0]
    assert torch.allclose((right[200:229] - torch.tensor([11.0, 11.0])).norm(dim=-1), torch.tensor(9.0))
    assert torch.allclose(right[-1], torch.tensor([111.0, 2.0]), atol=1e-4)
    assert (straight[:, 0] == 2.0).all() and straight[-1].tolist() == [2.0, -111.0]
    assert ((left[1:] - left[:-1]).norm(dim=-1) <= 0.5 + 1e-5).all()
    with pytest.raises(ValueError, match="destination='o0' is not allowed; destination must be one of"):
        route("o0")


@pytest.mark.parametrize(
    "other, expected",
    [
        (None, FASTER),  # an empty crossing
        ((MEETING_X, 2.0, 9.0, 0.0), SLOWER),  # it reaches the turn as the ego does
        ((MEETING_X - 40.0, 2.0, 9.0, 0.0), FASTER),  # 4.4 s later: past the 4 s horizon
        ((10.0, 2.0, 9.0, 0.0), FASTER),  # east of the crossing, moving away
        ((-1.6, 2.0, 0.0, 0.0), SLOWER),  # stopped on the ego's turn
        ((2.0, 45.0, 0.0, -12.0), FASTER),  # behind the ego on its approach, faster: it follows
        ((2.0, 18.0, 0.0, -2.0), SLOWER),  # 7 m bumper gap ahead, closing at 7 m/s: under 2 m + 1.5 s * 7 m/s
        ((-2.0, -30.0, 0.0, 9.0), SLOWER),  # oncoming, through the turn's path at x = -2 after 3.4 s
    ],
)
def test_the_rule_waits_for_a_vehicle_on_its_passage(other, expected):
    obs = observation(EGO) if other is None else observation(EGO, other)
    assert GapRule("o1")(obs).item() == expected


def test_the_rule_goes_on_once_it_cannot_stop_short():
    """3 m short of the crossing at 9 m/s (index 194; 1.2 s of its speed is 10.8 m): committed, it goes on."""
    ego = (2.0, 14.0, 0.0, -9.0)
    rule = GapRule("o1")
    flags = rule.assess(observation(ego, (MEETING_X + 18.0, 2.0, 9.0, 0.0))[None])
    assert flags["conflict"].item() and flags["committed"].item() and flags["action"].item() == FASTER
    assert GapRule("o1", brake=0.0)(observation(ego, (MEETING_X + 18.0, 2.0, 9.0, 0.0))).item() == SLOWER


def test_the_shield_replaces_going_with_waiting_only_on_a_conflict():
    clear, busy = observation(EGO), observation(EGO, (MEETING_X, 2.0, 9.0, 0.0))
    obs = torch.stack([torch.stack([clear, clear, clear]), torch.stack([busy, busy, busy])])  # [2, 3, 105]
    proposed = torch.tensor([[SLOWER, IDLE, FASTER], [SLOWER, IDLE, FASTER]])
    executed = GapShield("o1")(obs, proposed)
    assert executed.tolist() == [[SLOWER, IDLE, FASTER], [SLOWER, SLOWER, SLOWER]]


def test_the_variant_takes_the_roads_ranges_and_is_refused_elsewhere():
    shield = OmegaConf.to_container(compose_cfg(*GYM, "variant=gap_shield").variant, resolve=True)
    keys = shield["transforms"]["shield"]["shield"]
    assert (keys["destination"], keys["position_range"], keys["velocity_range"]) == ("o1", 100, 20)
    check_config(compose_cfg(*GYM, "variant=gap_shield"))
    assert_one_line_error(
        [*GYM, "variant=gap_shield", "env.config.destination=null"],
        "env.config.destination=None is not allowed; env.config.destination must be one of o1, o2, o3",
    )
    assert_one_line_error(
        ["backend=gym", "env=merge", "variant=gap_shield"],
        "env.id='merge-v0' is not allowed; env.id must be one of intersection-v0 for variant=gap_shield",
    )


def crossing_episode(policy, start_x: float) -> tuple[bool, bool]:
    """One episode of ``intersection-v0`` with no traffic but one constant-speed vehicle eastbound on y = 2 from
    ``start_x``: (crashed, arrived)."""
    cfg = OmegaConf.to_container(compose_cfg(*GYM).env.config, resolve=True)
    env = gym.make("intersection-v0", config={**cfg, "initial_vehicle_count": 0, "spawn_probability": 0.0})
    try:
        obs, _ = env.reset(seed=0)
        road = env.unwrapped.road
        crossing = Vehicle(road, [start_x, 2.0], heading=0.0, speed=9.0)
        crossing.route = []  # intersection-v0 clears vehicles without a route
        road.vehicles.append(crossing)
        for _ in range(13):
            action = policy(torch.as_tensor(obs, dtype=torch.float32).flatten())
            obs, _, terminated, truncated, info = env.step(int(action))
            if terminated or truncated:
                return bool(info["crashed"]), terminated and not info["crashed"]
        return False, False
    finally:
        env.close()


@pytest.mark.slow
def test_on_the_real_crossing_the_rule_lets_a_vehicle_pass_that_faster_hits():
    """Constant FASTER meets the crossing vehicle at some start; the rule, from the same start, lets it pass and
    then arrives."""
    starts = [x for x in range(-60, -20, 4) if crossing_episode(lambda obs: FASTER, float(x))[0]]
    assert starts, "no start on y = 2 puts the vehicle in constant FASTER's way"
    for start in starts[:2]:
        assert crossing_episode(GapRule("o1"), float(start)) == (False, True), start

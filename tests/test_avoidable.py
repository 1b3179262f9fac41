"""The avoidable-crash search on real highway-env scenes built by hand: a crash a lane change avoids, one that no
action avoids, a faithful replay from a copied state, the counts by hand, and the command line's one-line errors."""

from __future__ import annotations

import copy

import gymnasium
import highway_env  # noqa: F401  (registers the scenarios)
import pytest
from highway_env.vehicle.kinematics import Vehicle

from safedrive.analysis.avoidable import Crash, crash_search, replays, search, summary
from safedrive.avoidable import main
from safedrive.envs.highway import META_ACTIONS

IDLE, SLOWER, LEFT = META_ACTIONS["idle"], META_ACTIONS["slower"], META_ACTIONS["left"]
CONFIG = {"lanes_count": 3, "vehicles_count": 0, "duration": 20, "offroad_terminal": True}


def scene(boxed_in: bool):
    """The ego in the middle lane at 25 m/s, a car 25 m ahead at 10 m/s (a crash within 3 s at IDLE or SLOWER)
    and, if ``boxed_in``, a car beside it in each side lane at its speed."""
    env = gymnasium.make("highway-v0", config=CONFIG)
    env.reset(seed=0)
    base = env.unwrapped
    road, ego = base.road, base.vehicle
    road.vehicles = [ego]
    lane = road.network.get_lane(("0", "1", 1))
    ego.position, ego.heading, ego.speed = lane.position(100, 0), lane.heading_at(100), 25.0
    ego.lane_index = ego.target_lane_index = ("0", "1", 1)
    ego.speed_index = ego.speed_to_index(25.0)
    ego.target_speed = ego.index_to_speed(ego.speed_index)
    others = [(1, 125, 10.0)] + ([(0, 100, 25.0), (2, 100, 25.0)] if boxed_in else [])
    for index, x, speed in others:
        side = road.network.get_lane(("0", "1", index))
        road.vehicles.append(Vehicle(road, side.position(x, 0), side.heading_at(x), speed))
    return base, base.observation_type.observe()


def constant(action: int):
    return lambda obs: action


def test_a_lane_change_avoids_the_car_ahead():
    env, obs = scene(boxed_in=False)
    assert replays(env, [IDLE, IDLE]) and not replays(env, [IDLE])  # the policy (IDLE) runs into it at step 2
    assert search(env, obs, 1, constant(IDLE), after=3) == (LEFT,)  # the first action tried that clears it
    assert env.vehicle.speed == 25.0 and not env.vehicle.crashed  # the search left the state as it was


def test_boxed_in_no_single_action_avoids_it():
    env, obs = scene(boxed_in=True)
    assert search(env, obs, 1, constant(SLOWER), after=3) is None


def test_a_copied_episode_replays_its_crash():
    env, _ = scene(boxed_in=False)
    state = copy.deepcopy(env)
    actions = []
    while not env.vehicle.crashed:
        env.step(IDLE)
        actions.append(IDLE)
    assert replays(state, actions) and not replays(state, actions[:-1])


def test_the_episode_loop_records_each_crash():
    env, _ = scene(boxed_in=False)

    class Scene:  # the built scene as a fresh env each episode (reset returns it as it was built)
        unwrapped = None

        def reset(self, seed):
            self.unwrapped = copy.deepcopy(env)
            return self.unwrapped.observation_type.observe(), {}

        def close(self):
            pass

    crashes, driven = crash_search(Scene, constant(IDLE), episodes=2, seed=0, lookback=2, horizon=3)
    # the crash is at step 2; from the state before it (12 m apart, closing at 15 m/s) no action avoids it, from
    # the state before step 1 a lane change does
    assert [(crash.episode, crash.step, crash.replayed, crash.avoided_in) for crash in crashes] == [
        (0, 2, True, 2),
        (1, 2, True, 2),
    ]
    assert driven == 4 and crashes[0].sequence[0] == LEFT


def test_the_counts_by_hand():
    crashes = [
        Crash(0, 10, True, 1, (0,)),
        Crash(1, 12, True, None, None),
        Crash(2, 30, True, 2, (4, 0)),
        Crash(3, 8, False, None, None),
    ]
    assert summary(crashes, 5, 3) == {
        "episodes": 5,
        "crashes": 4,
        "replayed": 3,
        "avoidable_within": {1: 1, 2: 2, 3: 2},
    }


@pytest.mark.parametrize(
    "args, message",
    [
        (["--lookback", "0"], "error: --lookback=0 is not allowed; --lookback must be >= 1"),
        (["--horizon", "-1"], "error: --horizon=-1 is not allowed; --horizon must be >= 0"),
        (["--constant", "slower"], "error: --constant and --shield describe a reference policy: give --rule"),
    ],
)
def test_bad_arguments_are_one_line(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path), *args])
    err = capsys.readouterr().err.strip()
    assert exit_info.value.code == 2 and err.startswith(message), err
    assert len(err.splitlines()) == 1 and not list(tmp_path.iterdir())

"""The rule-based reference policy on hand-built observations; as a TensorDict actor in a Collector."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from safedrive.analysis.attribution import ACTION_NAMES
from safedrive.policies.rule import RulePolicy, rule_actor

LANES = 3
HIGHWAY_YAML = Path(__file__).resolve().parents[1] / "conf" / "env" / "highway.yaml"
A = {name: index for index, name in enumerate(ACTION_NAMES)}


def observation(*others: tuple[float, float, float], lane: int = 1, speed: float = 25.0) -> torch.Tensor:
    """A normalised [70] observation: the ego in ``lane``; others at ``(dx, dy, dvx)`` relative to it."""
    obs = torch.zeros(10, 7)
    obs[0] = torch.tensor([1.0, 1.0, 4.0 * lane / 12, speed / 80, 0.0, 1.0, 0.0])
    for row, (dx, dy, dvx) in enumerate(others, start=1):
        obs[row] = torch.tensor([1.0, dx / 200, dy / 12, dvx / 80, 0.0, 1.0, 0.0])
    return obs.flatten()


def act(obs: torch.Tensor, **kwargs) -> str:
    return ACTION_NAMES[RulePolicy(LANES, **kwargs)(obs).item()]


SLOW_AHEAD = (25.0, 0.0, -10.0)  # bumper gap 20 m, closing at 10 m/s: TTC 2 s


@pytest.mark.parametrize(
    "others, lane, expected",
    [
        ((), 1, "IDLE"),  # empty road
        (((60.0, 0.0, -5.0),), 1, "IDLE"),  # TTC 11 s > 8 s
        (((15.0, 0.0, 3.0),), 1, "IDLE"),  # close but pulling away
        (((30.0, 4.0, -10.0),), 1, "IDLE"),  # slow car, but in the next lane
        ((SLOW_AHEAD,), 1, "LANE_LEFT"),  # left lane clear: overtake on the left
        ((SLOW_AHEAD, (2.0, -4.0, 0.0)), 1, "LANE_RIGHT"),  # left blocked by a car alongside
        ((SLOW_AHEAD, (2.0, -4.0, 0.0), (-6.0, 4.0, 0.0)), 1, "SLOWER"),  # both sides blocked
        ((SLOW_AHEAD,), 0, "LANE_RIGHT"),  # leftmost lane: no lane to the left
        ((SLOW_AHEAD, (0.0, 4.0, 0.0)), 0, "SLOWER"),  # leftmost lane, right blocked
        ((SLOW_AHEAD,), 2, "LANE_LEFT"),
        ((SLOW_AHEAD, (3.0, -4.0, 0.0)), 2, "SLOWER"),  # rightmost lane, left blocked
        ((SLOW_AHEAD, (30.0, -4.0, -10.0)), 1, "LANE_RIGHT"),  # the left lane has its own slow car
        (((8.0, -2.0, -10.0),), 1, "LANE_RIGHT"),  # a car between two lanes is in both: ahead and on the left
    ],
)
def test_rule_decisions(others, lane, expected):
    assert act(observation(*others, lane=lane)) == expected


def test_the_nearest_vehicle_ahead_sets_the_time_to_collision():
    # nearest ahead pulls away; the one behind it is slow: the rule looks at the nearest only
    assert act(observation((15.0, 0.0, 2.0), (40.0, 0.0, -20.0))) == "IDLE"
    assert act(observation((15.0, 0.0, -2.0), (40.0, 0.0, 5.0))) == "LANE_LEFT"  # TTC 5 s


def test_absent_rows_are_ignored():
    obs = observation(SLOW_AHEAD, (2.0, -4.0, 0.0)).reshape(10, 7)
    obs[2, 0] = 0.0  # the car on the left is not there after all
    assert act(obs.flatten()) == "LANE_LEFT"


def test_ttc_threshold_is_a_parameter():
    obs = observation((45.0, 0.0, -5.0))  # TTC 8 s
    assert act(obs, ttc=8.5) == "LANE_LEFT"
    assert act(obs, ttc=7.5) == "IDLE"


def test_vectorised_over_batch_dimensions():
    batch = torch.stack(
        [
            observation(),
            observation(SLOW_AHEAD),
            observation(SLOW_AHEAD, lane=0),
            observation(SLOW_AHEAD, (0.0, 4.0, 0.0), lane=0),
        ]
    )
    expected = [A["IDLE"], A["LANE_LEFT"], A["LANE_RIGHT"], A["SLOWER"]]
    policy = RulePolicy(LANES)
    actions = policy(batch)
    assert actions.dtype == torch.long and actions.tolist() == expected
    assert policy(batch.reshape(2, 2, 70)).tolist() == [expected[:2], expected[2:]]


def test_rule_actor_is_a_tensordict_module():
    actor = rule_actor(LANES, ttc=8.0)
    assert actor.in_keys == ["observation"] and actor.out_keys == ["action"]
    td = actor(TensorDict({"observation": torch.stack([observation(), observation(SLOW_AHEAD)])}, [2]))
    assert td["action"].tolist() == [A["IDLE"], A["LANE_LEFT"]]


@pytest.mark.parametrize("kwargs", [{"lanes_count": 0}, {"ttc": -1.0}, {"front_gap": float("nan")}, {"rear_gap": -2.0}])
def test_rejects_bad_arguments(kwargs):
    args = {"lanes_count": LANES, **kwargs}
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        RulePolicy(**args)


def test_a_collector_runs_the_rule_on_the_envpool_backend():
    from torchrl.collectors import Collector

    from safedrive.envs.backends._envpool_env import EnvPoolHighwayEnv

    cfg = OmegaConf.to_container(OmegaConf.load(HIGHWAY_YAML), resolve=True)
    env = EnvPoolHighwayEnv(cfg["id"], {**cfg["config"], "duration": 20}, num_envs=2, num_threads=1, seed=3)
    collector = Collector(
        env, rule_actor(LANES), frames_per_batch=40, total_frames=40, auto_register_policy_transforms=False
    )
    batch = next(iter(collector))
    collector.shutdown()
    assert batch["action"].dtype == torch.long
    assert batch["action"].shape == (2, 20)
    assert ((batch["action"] >= 0) & (batch["action"] < 5)).all()

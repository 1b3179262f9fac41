"""Crash attribution on hand-built observations and on real highway-env crashes; action shares."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from safedrive.analysis.attribution import (
    ACTION_NAMES,
    CRASH_CLASSES,
    action_shares,
    attribute_crash,
    attribute_crashes,
    bumper_gap,
    crash_shares,
    denormalize,
)

LANES = 3
HIGHWAY_YAML = Path(__file__).resolve().parents[1] / "conf" / "env" / "highway.yaml"


def observation(*others: tuple[float, float], ego_lane: int = 1, ego_vy: float = 0.0, other_vy: float = 0.0):
    """A normalised [70] observation: the ego at 25 m/s in ``ego_lane``; others at ``(dx, dy)`` metres."""
    obs = torch.zeros(10, 7)
    obs[0] = torch.tensor([1.0, 1.0, 4.0 * ego_lane / 12, 25 / 80, ego_vy / 80, 1.0, 0.0])
    for row, (dx, dy) in enumerate(others, start=1):
        obs[row] = torch.tensor([1.0, dx / 200, dy / 12, -5 / 80, other_vy / 80, 1.0, 0.0])
    return obs.flatten()


# ------------------------------------------------------------------------------------------ hand-built


@pytest.mark.parametrize(
    "others, expected",
    [
        ([(5.2, 0.1)], "ego_into_other"),  # rear-ended the car ahead in the ego's lane
        ([(5.6, -1.5)], "ego_into_other"),  # ahead, offset but within half a lane
        ([(-5.1, 0.0)], "other_into_ego"),  # hit from behind
        ([(0.5, 2.8)], "other_into_ego"),  # side by side, in the next lane
        ([(4.5, 2.5)], "other_into_ego"),  # ahead but beside: cut in from the side
        ([(30.0, 0.0), (0.0, 8.0)], "unknown"),  # nobody near
        ([], "unknown"),  # nobody at all
    ],
)
def test_attribution_classes(others, expected):
    assert attribute_crash(observation(*others), LANES) == expected


def test_absent_rows_are_ignored_even_though_their_zeros_sit_on_the_ego():
    obs = observation((30.0, 0.0)).reshape(10, 7)
    obs[2, 0] = 0.0  # absent row, x = y = 0
    assert attribute_crash(obs, LANES) == "unknown"


def test_partner_is_the_smallest_bumper_gap_not_the_first_row_or_centre_distance():
    # row 1: level in the next lane, centres 4 m apart (gap 2 m); row 2: 5.5 m ahead (gap 0.5 m)
    assert attribute_crash(observation((0.0, 4.0), (5.5, 0.0)), LANES) == "ego_into_other"
    assert attribute_crash(observation((5.5, 0.0), (-5.2, 0.0)), LANES) == "other_into_ego"


def test_contact_gap_threshold():
    obs = observation((8.0, 0.0))  # 3 m bumper gap
    assert attribute_crash(obs, LANES) == "ego_into_other"
    assert attribute_crash(obs, LANES, contact_gap=2.5) == "unknown"


@pytest.mark.parametrize(
    "ego_vy, other_vy, expected",
    [(3.0, 0.0, "ego_into_other"), (0.0, -3.0, "other_into_ego"), (0.0, 0.0, "other_into_ego")],
)
def test_lane_change_fault_blames_whoever_moves_sideways(ego_vy, other_vy, expected):
    # partner 2.8 m to the ego's +y side; other_vy is relative to the ego, as in the observation
    obs = observation((0.5, 2.8), ego_vy=ego_vy, other_vy=other_vy - ego_vy)
    assert attribute_crash(obs, LANES) == "other_into_ego"
    assert attribute_crash(obs, LANES, lane_change_fault=True) == expected


def test_batched_attribution_keeps_row_major_order_and_accepts_numpy():
    batch = torch.stack([observation((5.2, 0.0)), observation((-5.2, 0.0)), observation(), observation((0.0, 2.5))])
    expected = ["ego_into_other", "other_into_ego", "unknown", "other_into_ego"]
    assert attribute_crashes(batch, LANES) == expected
    assert attribute_crashes(batch.reshape(2, 2, 10, 7).numpy(), LANES) == expected
    assert attribute_crashes(torch.zeros(0, 70), LANES) == []


def test_denormalize_uses_highway_env_ranges():
    obs = torch.zeros(2, 7)
    obs[0] = torch.tensor([1.0, 0.5, 0.25, 0.25, -0.5, 1.0, 0.0])
    metres = denormalize(obs.flatten(), lanes_count=4)
    assert metres.shape == (2, 7)
    # x: +-200 m, y: +-4 * 4 lanes, vx/vy: +-80 m/s, headings unscaled
    assert metres[0].tolist() == pytest.approx([1.0, 100.0, 4.0, 20.0, -40.0, 1.0, 0.0])
    with pytest.raises(ValueError, match="multiple of 7"):
        denormalize(torch.zeros(69), LANES)
    with pytest.raises(ValueError, match="lanes_count"):
        denormalize(torch.zeros(70), 0)


def test_bumper_gap():
    gaps = bumper_gap(torch.tensor([5.0, 8.0, 0.0, -8.0]), torch.tensor([0.0, 0.0, 5.0, 6.0]))
    assert gaps.tolist() == pytest.approx([0.0, 3.0, 3.0, 5.0])


def test_crash_shares():
    shares = crash_shares(["ego_into_other", "ego_into_other", "other_into_ego", "unknown"])
    assert shares == {"ego_into_other": 0.5, "other_into_ego": 0.25, "unknown": 0.25}
    assert crash_shares([]) == dict.fromkeys(CRASH_CLASSES, 0.0)
    with pytest.raises(ValueError, match="crash classes"):
        crash_shares(["mine"])


# ---------------------------------------------------------------------------------------- action shares


def test_action_shares():
    assert action_shares(torch.tensor([[1, 1], [4, 0]])) == [0.25, 0.5, 0.0, 0.0, 0.25]
    assert action_shares(np.array([3, 3, 3])) == [0.0, 0.0, 0.0, 1.0, 0.0]
    assert action_shares(torch.tensor([2.0, 0.0]), n_actions=3) == [0.5, 0.0, 0.5]
    assert action_shares(torch.zeros(0, dtype=torch.long)) == [0.0] * 5


@pytest.mark.parametrize("actions", [[0, 5], [-1], [0.5]])
def test_action_shares_rejects_bad_indices(actions):
    with pytest.raises(ValueError, match="actions"):
        action_shares(torch.tensor(actions))


def test_action_names_match_highway_env():
    from highway_env.envs.common.action import DiscreteMetaAction

    assert tuple(DiscreteMetaAction.ACTIONS_ALL[i] for i in range(5)) == ACTION_NAMES


# ----------------------------------------------------------------------------------- real highway-env


def crashes(env_id: str, count: int, max_episodes: int = 40):
    """``count`` IDLE crashes of a real env: (last observation, partner dx, dy in metres) each."""
    import gymnasium
    import highway_env  # noqa: F401  (registers the scenarios)

    config = OmegaConf.to_container(OmegaConf.load(HIGHWAY_YAML).config, resolve=True)
    env = gymnasium.make(env_id, config=config)
    found = []
    for seed in range(max_episodes):
        obs, _ = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(ACTION_NAMES.index("IDLE"))
            done = terminated or truncated
        ego = env.unwrapped.vehicle
        partners = [v for v in env.unwrapped.road.vehicles if v is not ego and v.crashed]
        if ego.crashed and partners:
            partner = min(partners, key=lambda v: np.linalg.norm(v.position - ego.position))
            found.append((obs, *(partner.position - ego.position), ego.position[1]))
        if len(found) == count:
            break
    env.close()
    assert len(found) == count, f"only {len(found)} crashes in {max_episodes} episodes"
    return found


@pytest.mark.parametrize("env_id, count", [("highway-v0", 1), ("highway-fast-v0", 4)])
def test_attribution_agrees_with_the_real_positions(env_id, count):
    for obs, dx, dy, ego_y in crashes(env_id, count):
        vehicles = denormalize(obs.flatten(), LANES)
        assert vehicles[0, 2].item() == pytest.approx(ego_y, abs=1e-3)  # the ego row is absolute
        offsets = (vehicles[1:, 1:3] - torch.tensor([dx, dy], dtype=torch.float32)).norm(dim=-1)
        assert offsets.min().item() < 1e-2  # the partner is observed where the simulator has it
        truth = "ego_into_other" if dx > 0 and abs(dy) < 2.0 else "other_into_ego"
        assert attribute_crash(obs.flatten(), LANES) == truth

"""Hindsight corrections (``safedrive.hindsight``): the replay they rest on, one crash corrected and checked step by
step on real EnvPool, the counts by hand, the files the command writes, and its one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import envpool
import numpy as np
import pytest
import torch

from safedrive.analysis.hindsight import Correction, Episode, correct, drive, summary
from safedrive.envs.backends._envpool_env import add_headings
from safedrive.envs.highway import META_ACTIONS
from safedrive.hindsight import CORRECTIONS, OUT, main, setup

DAGGER = ["+experiment=driver_kickstart_dagger"]  # its teacher: constant SLOWER, lane changes at TTC 20, the shield
CRASHING = 1_000_000_017  # a seed whose first episode the teacher crashes, on step 56
SLOWER, LANE_RIGHT = META_ACTIONS["slower"], META_ACTIONS["right"]
STUDENT = Path(__file__).parents[1] / "zoo/refitted_students/seed1"  # a committed refitted student
STUDENT_CRASH = 1_500_000_003  # a seed whose first episode it crashes, on step 39, after its own LANE_RIGHT


def changed_then_driven(kwargs, seed: int, actions: list[int], driver, steps: int) -> Episode:
    """Replays ``actions`` (the last one the changed action) on a fresh pool, then lets ``driver`` drive to step
    ``steps``, the episode's end or a crash; by hand, beside the search's own ``clear_after``."""
    episode = Episode(kwargs, seed)
    for action in actions:
        episode.step(action)
    while not episode.crashed and not episode.over and episode.steps < steps:
        episode.step(int(driver(episode.observation)))
    return episode


@pytest.fixture(scope="module")
def teacher_env():
    with torch.no_grad():
        yield setup(DAGGER)


def test_a_fresh_one_env_pool_is_env_i_of_a_pool(teacher_env):
    """The fact the search rests on: env ``i`` of a pool seeded ``s`` drives the first episode of a one-env pool
    seeded ``s + i``, so that a fresh pool replays any env's first episode."""
    teacher, kwargs = teacher_env
    pool = envpool.make_gymnasium("highway-v0", num_envs=3, num_threads=1, seed=CRASHING - 2, **kwargs)
    obs, _ = pool.reset()
    actions, observations, crash = drive(kwargs, CRASHING, teacher)
    for t, action in enumerate(actions):
        flat = add_headings(torch.from_numpy(obs)).flatten(-2, -1)
        torch.testing.assert_close(flat[2], observations[t])
        obs, _, _, _, info = pool.step(np.array([SLOWER, SLOWER, action], dtype=np.int32))
    assert crash == len(actions) == 56 and bool(info["crashed"][2])


def test_a_crash_and_its_correction_step_by_step(teacher_env):
    teacher, kwargs = teacher_env
    found, observation = correct(kwargs, CRASHING, teacher, lookback=8, horizon=5)
    assert found == Correction(CRASHING, 56, True, back=1, action=LANE_RIGHT, policy_action=SLOWER)
    actions, observations, _ = drive(kwargs, CRASHING, teacher)
    torch.testing.assert_close(observation, observations[55])  # the state of step 56, where the action changes
    assert actions[55] == SLOWER

    def after(last: int, steps: int) -> Episode:
        return changed_then_driven(kwargs, CRASHING, [*actions[:55], last], teacher, steps)

    # the correction: clear for 5 steps past the crash step, the teacher driving again
    corrected = after(LANE_RIGHT, 61)
    assert not corrected.crashed and corrected.steps == 61
    # the actions before it in meta-action order do not avoid the crash
    for action in (META_ACTIONS["left"], META_ACTIONS["idle"]):
        assert after(action, 61).crashed


def test_the_counts_by_hand():
    crashes = [
        Correction(1, 40, True, back=1, action=0, policy_action=4),
        Correction(2, 50, True, back=3, action=2, policy_action=4),
        Correction(3, 60, True),
        Correction(4, 70, False),
    ]
    counted = summary(crashes, episodes=10, lookback=3)
    assert counted["crashes"] == 4 and counted["replayed"] == 3
    assert counted["corrected_within"] == {1: 1, 2: 1, 3: 2}
    assert counted["actions"] == {0: 1, 1: 0, 2: 1, 3: 0, 4: 0}


def test_the_command_writes_the_corrections(tmp_path, capsys):
    out = tmp_path / "hindsight"
    record = main([str(out), *DAGGER, "--episodes", "3", "--seed", str(CRASHING - 1), "--lookback", "2"])
    saved = torch.load(out / CORRECTIONS, weights_only=True)
    written = json.loads((out / OUT).read_text())
    assert written["crashes"] == len(written["crash_list"]) == record["crashes"] >= 1
    corrected = [crash for crash in written["crash_list"] if crash["action"] is not None]
    assert saved["observation"].shape == (len(corrected), 70) and saved["action"].tolist() == [
        crash["action"] for crash in corrected
    ]
    assert {"seed": CRASHING, "step": 56, "back": 1, "action": LANE_RIGHT}.items() <= corrected[0].items()
    assert "3/3 episodes" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--episodes", "0"], "--episodes=0 is not allowed; --episodes must be >= 1"),
        (["--lookback", "0"], "--lookback=0 is not allowed; --lookback must be >= 1"),
        (["--seed", str(2**31 - 1)], f"--seed={2**31 - 1} is not allowed; --seed + --episodes must be < 2**31"),
        (["--policy", str(STUDENT), "variant=soft"], "drives on its own run's config; give no overrides with it"),
        (["--policy", "docs"], "--policy='docs' is not allowed; it must be a directory with a checkpoint.pt"),
    ],
)
def test_bad_flags_are_one_line(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit):
        main([str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "out").exists()


def test_a_variant_without_a_teacher_is_one_line_and_writes_nothing(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main([str(tmp_path / "out"), "variant=soft", "--episodes", "2"])
    err = capsys.readouterr().err.strip()
    assert err == "error: variant=soft has no teacher; give a variant with variant.agent.teacher"
    assert not (tmp_path / "out").exists()


def test_a_trained_policy_drives_and_is_corrected_step_by_step(tmp_path):
    """``--policy``: the student drives, crashes, and drives again after the changed action, which the search
    finds on the last step (LANE_LEFT in place of its LANE_RIGHT) and which keeps it clear 5 steps past the
    crash; the student's other actions there do not."""
    record = main([str(tmp_path), "--policy", str(STUDENT), "--episodes", "1", "--seed", str(STUDENT_CRASH)])
    assert record["policy"] == str(STUDENT) and record["crashes"] == 1 and record["corrected_within"][1] == 1
    found = record["crash_list"][0]
    assert {"step": 39, "back": 1, "action": META_ACTIONS["left"], "policy_action": LANE_RIGHT}.items() <= found.items()
    student, kwargs = setup([], STUDENT)
    actions, _, crash = drive(kwargs, STUDENT_CRASH, student)
    assert crash == len(actions) == 39 and actions[38] == LANE_RIGHT

    def crashes_after(last: int) -> bool:
        return changed_then_driven(kwargs, STUDENT_CRASH, [*actions[:38], last], student, 44).crashed

    assert not crashes_after(META_ACTIONS["left"])
    assert crashes_after(LANE_RIGHT)
    saved = torch.load(tmp_path / CORRECTIONS, weights_only=True)
    assert saved["action"].tolist() == [META_ACTIONS["left"]] and saved["teacher_action"].tolist() == [LANE_RIGHT]

"""The teacher that changes lanes early (``change_ttc``): its decisions on hand-built observations, its identity
with the plain teacher at the shield's own threshold on real env states, and its reference evaluation."""

from __future__ import annotations

import json

import pytest
import torch
from conftest import TINY_ENVPOOL, assert_one_line_error, compose_cfg, env_of
from tensordict.nn import TensorDictModule
from test_rule import LANES, A, observation

from safedrive.common.errors import ConfigError
from safedrive.evaluate import main as evaluate
from safedrive.policies.teacher import Teacher

# bumper gap 40 m, closing at 2 m/s: a time to collision of 20 s, far above the shield's 8 s
FAR_SLOW = (45.0, 0.0, -2.0)


def early(change_ttc: float | None, shield: bool = True) -> Teacher:
    return Teacher(LANES, constant="slower", shield=shield, change_ttc=change_ttc)


@pytest.mark.parametrize(
    "others, lane, change_ttc, expected",
    [
        ((FAR_SLOW,), 1, None, "SLOWER"),  # the plain teacher waits for the shield
        ((FAR_SLOW,), 1, 15.0, "SLOWER"),  # 20 s is not under 15 s
        ((FAR_SLOW,), 1, 25.0, "LANE_LEFT"),  # 20 s is under 25 s, and the left lane is clear
        ((FAR_SLOW, (2.0, -4.0, 0.0)), 1, 25.0, "LANE_RIGHT"),  # a car alongside on the left
        ((FAR_SLOW, (2.0, -4.0, 0.0), (-6.0, 4.0, 0.0)), 1, 25.0, "SLOWER"),  # both sides blocked: keep braking
        ((FAR_SLOW, (50.0, -4.0, -2.0)), 1, 25.0, "LANE_RIGHT"),  # the left lane's own slow car: 22.5 s
        ((), 1, 25.0, "SLOWER"),  # an empty road: the constant
        (((25.0, 0.0, -10.0),), 2, 25.0, "LANE_LEFT"),  # TTC 2 s in the right lane: the early change, the shield's
    ],
)
def test_early_lane_changes_by_hand(others, lane, change_ttc, expected):
    assert A[expected] == early(change_ttc)(observation(*others, lane=lane)).item()


def test_at_the_shields_threshold_it_is_the_plain_teacher_on_real_states():
    """The rule at the shield's own ttc changes lanes exactly where the shield overrules SLOWER with a lane
    change, so ``change_ttc=8`` (the shield's ``ttc``) is the plain teacher, state for state; 20 s is not."""
    cfg = compose_cfg(*TINY_ENVPOOL)
    env = env_of(cfg, seed=4)
    plain = early(None)
    states = env.rollout(60, TensorDictModule(plain, ["observation"], ["action"]), break_when_any_done=False)
    env.close()
    observations = states["observation"].reshape(-1, 70)
    torch.testing.assert_close(early(8.0)(observations), plain(observations))
    assert (early(20.0)(observations) != plain(observations)).any()


def test_bad_change_ttc_is_one_line():
    assert_one_line_error(
        ["variant=kickstart", "variant.agent.teacher.change_ttc=-2"], "variant.agent.teacher.change_ttc=-2 is not"
    )
    with pytest.raises(ConfigError, match="give it with a constant only"):
        Teacher(LANES, constant=None, change_ttc=20.0)
    assert_one_line_error(
        ["variant=kickstart", "variant.agent.teacher.change_ttc=20", "+variant.agent.teacher.first=right"],
        "variant.agent.teacher.first is not a known key",
    )


def test_the_early_teacher_is_a_reference_of_evaluate(tmp_path, capsys):
    """``--change-ttc`` at the shield's ttc gives the plain reference's episodes, number for number; at 20 s it
    proposes lane changes of its own."""
    common = ["--rule", "--constant", "slower", "--shield", "--episodes", "6", "--num-envs", "3"]
    [plain] = evaluate([str(tmp_path / "plain"), *common])
    [same] = evaluate([str(tmp_path / "same"), *common, "--change-ttc", "8"])
    assert same["metrics"] == plain["metrics"] and same["variant"] == "slower, lane changes at TTC 8 s + shield"
    [far] = evaluate([str(tmp_path / "far"), *common, "--change-ttc", "20"])
    assert json.loads((tmp_path / "far" / "eval.json").read_text())["change_ttc"] == 20.0
    assert far["action_shares"]["SLOWER"] < 1.0 == plain["action_shares"]["SLOWER"]
    with pytest.raises(SystemExit) as info:
        evaluate([str(tmp_path), "--rule", "--change-ttc", "20"])
    assert info.value.code == 2 and "give --rule --constant as well" in capsys.readouterr().err


def test_ttc_with_a_constant_is_refused_in_one_line(tmp_path, capsys):
    """``--ttc`` is the rule's threshold: with ``--constant`` (behind the shield's own) it would be ignored."""
    with pytest.raises(SystemExit) as info:
        evaluate([str(tmp_path), "--rule", "--constant", "slower", "--shield", "--ttc", "10"])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and "\n" not in err and "--ttc is not allowed with --constant" in err, err
    assert not any(tmp_path.iterdir())  # refused before anything is written


BEHIND_RIGHT = (-6.0, 4.0, 0.0)  # 1 m behind in the right lane (within the 3 m gap); it does not close on the ego
IMMINENT = (10.0, 0.0, -10.0)  # bumper gap 5 m, closing at 10 m/s: a time to collision of 0.5 s
BEHIND_LEFT, BESIDE_LEFT = (-7.0, -4.0, 0.0), (2.0, -4.0, 0.0)  # 2 m behind (within the 3 m gap), and beside


@pytest.mark.parametrize(
    "others, last_ttc, expected",
    [
        ((IMMINENT, BEHIND_LEFT, BEHIND_RIGHT), 1.0, "LANE_LEFT"),  # both sides within the gaps: swerve, left first
        ((IMMINENT, BEHIND_LEFT, BEHIND_RIGHT), 0.4, "SLOWER"),  # 0.5 s is not under 0.4 s: the shield brakes
        ((IMMINENT, BEHIND_LEFT, BEHIND_RIGHT), None, "SLOWER"),  # no swerve
        ((IMMINENT, BESIDE_LEFT, BEHIND_RIGHT), 1.0, "LANE_RIGHT"),  # a car beside on the left: the right lane
        ((IMMINENT, BESIDE_LEFT, (-2.0, 4.0, 0.0)), 1.0, "SLOWER"),  # cars beside on both sides: brake
        ((IMMINENT, BEHIND_LEFT, BEHIND_RIGHT, (20.0, -4.0, -10.0)), 1.0, "LANE_RIGHT"),  # the left lane: 1.5 s
        ((IMMINENT,), 1.0, "LANE_LEFT"),  # a clear lane: the shield's own change, kept
        ((FAR_SLOW, BEHIND_LEFT, BEHIND_RIGHT), 1.0, "SLOWER"),  # 20 s ahead: no swerve
    ],
)
def test_the_last_moment_swerve_by_hand(others, last_ttc, expected):
    teacher = Teacher(LANES, constant="slower", shield=True, change_ttc=20.0, last_ttc=last_ttc)
    assert A[expected] == teacher(observation(*others, lane=1)).item()
    plain = Teacher(LANES, constant="slower", shield=True, last_ttc=1.0)  # without the early lane changes too
    assert A["LANE_LEFT"] == plain(observation(IMMINENT, BEHIND_LEFT, BEHIND_RIGHT, lane=1)).item()


def test_swerving_marks_where_the_swerve_changes_the_action_by_hand():
    """A swerve (both sides within the gaps), the shield's own change (not a swerve), a far car, and the same
    swerve state for a teacher without ``last_ttc``, in one batch."""
    states = torch.stack(
        [
            observation(IMMINENT, BEHIND_LEFT, BEHIND_RIGHT, lane=1),
            observation(IMMINENT, lane=1),
            observation(FAR_SLOW, BEHIND_LEFT, BEHIND_RIGHT, lane=1),
        ]
    )
    teacher = Teacher(LANES, constant="slower", shield=True, change_ttc=20.0, last_ttc=1.0)
    assert teacher.swerving(states).tolist() == [True, False, False]
    assert teacher(states).tolist() == [A["LANE_LEFT"], A["LANE_LEFT"], A["SLOWER"]]
    assert teacher.planned(states).tolist() == [A["SLOWER"], A["LANE_LEFT"], A["SLOWER"]]
    assert teacher.swerving(states.reshape(3, 1, 70)).shape == (3, 1)
    assert not Teacher(LANES, constant="slower", shield=True, change_ttc=20.0).swerving(states).any()


def test_a_bad_last_ttc_is_one_line():
    assert_one_line_error(
        ["variant=kickstart", "variant.agent.teacher.last_ttc=-1"], "variant.agent.teacher.last_ttc=-1 is not"
    )


def test_the_swerve_is_a_reference_of_evaluate(tmp_path, capsys):
    """``--last-ttc`` puts the shield inside the teacher, so that the swerve acts on the shield's action; at 0 s
    (no time to collision is under it) that gives the reference behind the shield transform, number for number."""
    common = ["--rule", "--constant", "slower", "--shield", "--episodes", "6", "--num-envs", "3", "--change-ttc", "20"]
    [outside] = evaluate([str(tmp_path / "outside"), *common])
    [inside] = evaluate([str(tmp_path / "inside"), *common, "--last-ttc", "0"])
    assert inside["metrics"] == outside["metrics"] and inside["per_episode"] == outside["per_episode"]
    [swerve] = evaluate([str(tmp_path / "swerve"), *common, "--last-ttc", "1"])
    assert json.loads((tmp_path / "swerve" / "eval.json").read_text())["last_ttc"] == 1.0
    assert swerve["variant"] == "slower, lane changes at TTC 20 s, a swerve under 1 s + shield"
    with pytest.raises(SystemExit) as info:
        evaluate([str(tmp_path / "bare"), "--rule", "--constant", "slower", "--last-ttc", "1"])
    assert info.value.code == 2 and "give --rule --constant --shield as well" in capsys.readouterr().err
    assert not (tmp_path / "bare").exists()  # refused before anything is written

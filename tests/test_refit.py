"""The last cloning pass (``safedrive.refit``): the weight teaches a rare swerve that the unweighted pass does not,
the fit counted by hand, a tiny DAgger run refitted and evaluated, and the one-line refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch
from conftest import TINY_ENVPOOL, compose_cfg
from tensordict.nn import TensorDictModule
from test_teacher import BEHIND_LEFT, BEHIND_RIGHT, FAR_SLOW, IMMINENT, LANES, observation

import safedrive.training.trainer
from safedrive.agents.refit import RefitSettings, aggregated, fit, refit
from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.evaluate import main as evaluate
from safedrive.models.networks import make_actor
from safedrive.policies.teacher import Teacher
from safedrive.refit import main as refit_main

SWERVING = Teacher(LANES, constant="slower", shield=True, change_ttc=20.0, last_ttc=1.0)
MLP = {"name": "mlp", "hidden_sizes": [32], "activation": "tanh", "obs_norm": False}
DAGGER = [
    *TINY_ENVPOOL,
    "logger=csv",
    "variant=kickstart",
    "ppo.total_frames=256",
    "variant.agent.warmup_frames=128",
    "variant.agent.aggregate=200",
    "variant.agent.teacher.change_ttc=20",
    "variant.agent.teacher.last_ttc=1.5",
]


def dataset() -> tuple[torch.Tensor, torch.Tensor]:
    """99 states where the teacher brakes behind a far car, and the one where it swerves to LANE_LEFT."""
    braking = observation(FAR_SLOW, BEHIND_LEFT, BEHIND_RIGHT)
    states = torch.stack([braking] * 99 + [observation(IMMINENT, BEHIND_LEFT, BEHIND_RIGHT)])
    return states, SWERVING(states)


@pytest.mark.parametrize("weight, copied", [(50.0, 1), (1.0, 0)])
def test_the_weight_teaches_the_rare_swerve(weight, copied):
    states, taught = dataset()
    assert taught.tolist() == [4] * 99 + [0]
    torch.manual_seed(0)
    actor = make_actor(70, 5, MLP)
    settings = RefitSettings(swerve_weight=weight, epochs=50, lr=1e-2, minibatch=25)
    record = refit(actor, SWERVING, states, taught, settings)
    assert record["before"]["swerves"] == 1 and len(record["epochs"]) == 50
    after = record["epochs"][-1]
    assert after["swerves_agreed"] == copied  # unweighted, the one swerve is lost among 99 SLOWERs
    assert after["lane_changes_agreed"] == copied and after["false_changes"] == 0


class GivenLogits(torch.nn.Module):
    """An actor stand-in whose logits are fixed rows, whatever the observations."""

    def __init__(self, logits: torch.Tensor) -> None:
        super().__init__()
        self.module = [TensorDictModule(lambda obs: logits[: len(obs)], in_keys=["observation"], out_keys=["logits"])]


def test_the_fit_by_hand():
    states, taught = dataset()
    proposed = torch.tensor([4] * 97 + [2, 0, 0])  # two false changes, and the swerve copied
    actor = GivenLogits(torch.nn.functional.one_hot(proposed, 5).float())
    assert fit(actor, states, taught, SWERVING.swerving(states)) == {
        "agreement": pytest.approx(98 / 100),
        "swerves": 1,
        "swerves_agreed": 1,
        "lane_changes": 1,
        "lane_changes_agreed": 1,
        "false_changes": 2,
    }


@pytest.fixture(scope="module")
def dagger_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("refit") / "run"
    safedrive.training.trainer.train(compose_cfg(*DAGGER), run)
    return run


def test_a_tiny_dagger_run_refits_and_evaluates(dagger_run, tmp_path):
    out = tmp_path / "refit"
    record = refit_main([str(dagger_run), str(out), "--epochs", "2", "--no-progress"])
    state = load_checkpoint(dagger_run / "checkpoint.pt")
    observation_, taught = aggregated(state)
    assert len(taught) == 200 == record["states"]  # the ring's 200 latest of the run's 256 states
    teacher = Teacher(**{k: v for k, v in state["config"]["variant"]["agent"]["teacher"].items() if k != "_target_"})
    assert record["before"]["swerves"] == int(teacher.swerving(observation_).sum())
    saved = json.loads((out / "refit.json").read_text())
    assert saved["swerve_weight"] == 100.0 and len(saved["epochs"]) == 2 and saved["run"] == str(dagger_run)
    refitted = load_checkpoint(out / "checkpoint.pt")
    assert refitted["policy"].keys() == state["policy"].keys() and "critic" not in refitted
    assert any(not torch.equal(refitted["policy"][k], state["policy"][k]) for k in state["policy"])
    [result] = evaluate([str(out), "--episodes", "2", "--num-envs", "2"])
    assert result["episodes"] == 2


def test_refusals_are_one_line_and_write_nothing(dagger_run, tmp_path, capsys):
    plain = tmp_path / "plain"
    safedrive.training.trainer.train(compose_cfg(*TINY_ENVPOOL, "logger=csv"), plain)
    capsys.readouterr()
    cases = [
        ([str(plain), str(tmp_path / "a")], "its variant has no teacher"),
        ([str(tmp_path / "none"), str(tmp_path / "b")], "no checkpoint.pt and config.yaml there"),
        ([str(dagger_run), str(tmp_path / "c"), "--epochs", "0"], "--epochs=0 is not allowed; it must be >= 1"),
        ([str(dagger_run), str(tmp_path / "d"), "--lr", "0"], "--lr=0.0 is not allowed; it must be > 0"),
        ([str(dagger_run), str(plain)], f"out={str(plain)!r} already holds a checkpoint.pt"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as info:
            refit_main(argv)
        err = capsys.readouterr().err.strip()
        assert info.value.code == 2 and "\n" not in err and message in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"]  # nothing written by a refusal


def test_a_dataset_and_swerves_are_needed(dagger_run, tmp_path, capsys):
    with pytest.raises(ConfigError, match=r"no aggregated dataset: train with variant\.agent\.aggregate"):
        aggregated({"kickstart": {"frames": 10}})
    run = tmp_path / "no_swerve"
    shutil.copytree(dagger_run, run)
    state = load_checkpoint(run / "checkpoint.pt")
    state["config"]["variant"]["agent"]["teacher"]["last_ttc"] = None
    torch.save(state, run / "checkpoint.pt")
    with pytest.raises(SystemExit) as info:
        refit_main([str(run), str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert info.value.code == 2 and "--swerve-weight=100.0: the run's teacher has no last_ttc" in err, err
    record = refit_main([str(run), str(tmp_path / "out"), "--swerve-weight", "1", "--no-progress"])
    assert record["before"]["swerves"] == 0 and (tmp_path / "out" / "checkpoint.pt").is_file()
    assert (len(record["epochs"]), record["lr"]) == (3, 3e-5)  # the defaults: three epochs at 3e-5

"""Runs written before the modules moved into sub-packages (``tests/data/legacy_runs``, made by main at d69fee1)
still evaluate, resume and report with today's code, and give the numbers that the old code wrote."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from safedrive import evaluate, report
from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.resume import resume_config
from safedrive.config.saved import load_saved
from safedrive.training.logs import whole_rows
from safedrive.training.trainer import train
from tests.conftest import compose_cfg

LEGACY = Path(__file__).parent / "data" / "legacy_runs"
COMPLETE = ("baseline_seed42", "lagrangian_shield_seed42")


@pytest.fixture
def legacy(tmp_path: Path) -> Path:
    """A copy of the legacy runs (evaluation and resume write into them)."""
    return Path(shutil.copytree(LEGACY, tmp_path / "legacy_runs"))


def test_the_committed_runs_name_the_old_module_paths():
    """The fixture is what it claims: configs and checkpoints of the flat layout."""
    saved = OmegaConf.load(LEGACY / "lagrangian_shield_seed42" / "config.yaml")
    assert saved.variant.agent._target_ == "safedrive.lagrangian.LagrangianAgent"
    assert saved.variant.transforms.shield.shield._target_ == "safedrive.rule.TTCShield"
    assert "_target_" not in saved.backend


def test_their_configs_and_checkpoints_read_as_todays():
    run = LEGACY / "lagrangian_shield_seed42"
    for config in (load_saved(run), OmegaConf.create(load_checkpoint(run / "checkpoint.pt")["config"])):
        assert config.variant.agent._target_ == "safedrive.agents.lagrangian.LagrangianAgent"
        assert config.variant.transforms.shield.shield._target_ == "safedrive.policies.rule.TTCShield"
    assert (
        OmegaConf.load(LEGACY / "baseline_seed42" / "config.yaml").variant.agent._target_ == "safedrive.agent.PPOAgent"
    )
    assert load_saved(LEGACY / "baseline_seed42").variant.agent._target_ == "safedrive.agents.ppo.PPOAgent"


@pytest.mark.parametrize("bare", [False, True])
def test_they_evaluate_to_the_episodes_the_old_code_measured(legacy, bare):
    runs = COMPLETE if not bare else ("lagrangian_shield_seed42",)
    name = "eval_bare.json" if bare else "eval.json"
    old = {run: json.loads((LEGACY / run / name).read_text()) for run in runs}
    args = [str(legacy), "--episodes", "10", "--num-envs", "5"] if not bare else [str(legacy / runs[0])]
    evaluate.main([*args, "--episodes", "10", "--num-envs", "5", *(["--bare"] if bare else [])])
    for run in runs:
        new = json.loads((legacy / run / name).read_text())
        assert new["per_episode"] == old[run]["per_episode"]
        assert new["metrics"] == old[run]["metrics"] and new["action_shares"] == old[run]["action_shares"]


def test_a_killed_run_resumes_to_the_rows_the_old_code_wrote(legacy):
    run = legacy / "lagrangian_shield_killed"
    assert load_checkpoint(run / "checkpoint.pt")["frames"] == 1024  # killed after its first checkpoint
    train(resume_config(compose_cfg(f"resume={run}"), run), run)  # what resume=<run> does
    expected = json.loads((LEGACY / "lagrangian_shield_killed.resumed.json").read_text())
    scalars = run / "csv" / "scalars"
    written = {str(p.relative_to(scalars).with_suffix("")): p for p in scalars.rglob("*.csv")}
    new = {"train/collisions_per_100km"}  # logged since; the old code wrote no such file
    assert sorted(tag for tag in written if not tag.startswith("perf/") and tag not in new) == sorted(expected)
    for tag, rows in expected.items():
        got = [line.rstrip("\n").split(",") for _, line in whole_rows(written[tag])]
        want = [row.split(",") for row in rows]
        assert [frames for frames, _ in got] == [frames for frames, _ in want], tag
        values, old = [float(v) for _, v in got], [float(v) for _, v in want]
        if tag == "loss/clip_fraction":  # one ratio of the 4,096 of a batch's passes may sit on the clip boundary
            assert values == pytest.approx(old, rel=0, abs=1 / 4096 + 1e-9), tag
        elif tag.startswith("loss/"):
            # The update's statistics are float32 reductions whose last digits depend on the CPU's vector kernels:
            # on an AVX2 machine they differ from the fixture's by 1e-7 after the first resumed update, and by at most
            # 3e-5 (the entropy, rel 2e-5) or rel 5e-4 at 1e-6 (the objective) by the end.
            assert values == pytest.approx(old, rel=1e-4, abs=5e-6), tag
        else:  # what the env and the policy's actions made: exact, so a wrong restore still shows
            assert values == old, tag
    assert load_checkpoint(run / "checkpoint.pt")["complete"]


def test_they_report(legacy, tmp_path, capsys):
    (legacy / "lagrangian_shield_killed").rename(tmp_path / "not_evaluated")  # the report needs every eval.json
    report.main([str(legacy), "--out", str(tmp_path / "report")])
    text = (tmp_path / "report" / "report.md").read_text()
    assert "PPO-Baseline" in text and "PPO-Lagrangian + shield" in text
    assert "pools runs" not in capsys.readouterr().out

"""checkpoint.keep_frames: a real run keeps snapshots at chosen frames, each a run directory of its own."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import compose_cfg

from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint
from safedrive.config.cli import check_command_line
from safedrive.evaluate import main as evaluate
from safedrive.training.logs import csv_steps
from safedrive.training.snapshots import keep_snapshots, run_label, snapshot_dir
from safedrive.training.trainer import train

BATCH = 64
RUN = [
    "backend.num_envs=4",
    "env.config.duration=20",
    f"ppo.frames_per_batch={BATCH}",
    "ppo.minibatch_size=32",
    "ppo.num_epochs=2",
    "logger=csv",
    "progress=false",
]


@pytest.fixture(scope="module")
def kept(tmp_path_factory) -> Path:
    """A 640-frame run (10 batches) that keeps 192 (a batch boundary), 200 (inside the fourth batch) and 640."""
    run = tmp_path_factory.mktemp("kept") / "run"
    train(compose_cfg(*RUN, "ppo.total_frames=640", "checkpoint.keep_frames=[192,200,640]"), run)
    return run


def test_each_snapshot_is_the_first_checkpoint_at_or_past_its_frames(kept):
    assert sorted(p.name for p in (kept / "snapshots").iterdir()) == ["192", "200", "640"]  # no temporary left
    frames = {k: load_checkpoint(snapshot_dir(kept, k) / "checkpoint.pt")["frames"] for k in (192, 200, 640)}
    assert frames == {192: 192, 200: 256, 640: 640}
    for keep, at in frames.items():
        assert csv_steps(snapshot_dir(kept, keep) / "csv" / "scalars") == list(range(BATCH, at + 1, BATCH))
        state = load_checkpoint(snapshot_dir(kept, keep) / "checkpoint.pt")
        assert [step for step, _ in state["history"]] == list(range(BATCH, at + 1, BATCH))
        assert (snapshot_dir(kept, keep) / "config.yaml").read_text() == (kept / "config.yaml").read_text()
    final, last = (load_checkpoint(p / "checkpoint.pt") for p in (kept, snapshot_dir(kept, 640)))
    assert final["complete"] and last["complete"]
    for name, tensor in final["policy"].items():
        torch.testing.assert_close(tensor, last["policy"][name], rtol=0, atol=0)


def test_a_snapshot_holds_the_policy_of_a_run_that_stopped_there(kept, tmp_path):
    """Table 1's constant learning rate: the first 3 batches of a 640-frame run are a 192-frame run."""
    short = train(compose_cfg(*RUN, "ppo.total_frames=192"), tmp_path / "short")
    assert len(short) == 3
    snapshot, stopped = (load_checkpoint(p / "checkpoint.pt") for p in (snapshot_dir(kept, 192), tmp_path / "short"))
    for name, tensor in stopped["policy"].items():
        torch.testing.assert_close(tensor, snapshot["policy"][name], rtol=0, atol=0)
    assert not snapshot["complete"]


def test_a_snapshot_evaluates_as_a_run_and_tables_name_it_by_its_run(kept, capsys):
    evaluate([str(snapshot_dir(kept, 192)), "--episodes", "4", "--num-envs", "4"])
    result = json.loads((snapshot_dir(kept, 192) / "eval.json").read_text())
    assert result["frames"] == 192 and result["episodes"] == 4
    assert not (kept / "eval.json").exists()
    assert run_label(snapshot_dir(kept, 192)) == "run@192" and run_label(kept) == "run"
    assert "| run@192 | " in capsys.readouterr().out


def test_a_snapshot_already_there_is_kept_and_a_cut_copy_is_replaced(kept, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("checkpoint.pt", "config.yaml"):
        (run / name).write_bytes((snapshot_dir(kept, 640) / name).read_bytes())
    (run / "snapshots" / ".300.tmp").mkdir(parents=True)  # a copy that a kill cut short
    (run / "snapshots" / ".300.tmp" / "checkpoint.pt").write_bytes(b"cut")
    made = keep_snapshots(run, 640, [100, 300, 1000])
    assert made == [snapshot_dir(run, 100), snapshot_dir(run, 300)]  # 1000 frames not reached
    assert sorted(p.name for p in (run / "snapshots").iterdir()) == ["100", "300"]
    assert load_checkpoint(snapshot_dir(run, 300) / "checkpoint.pt")["frames"] == 640
    assert keep_snapshots(run, 640, [100, 300]) == []  # made once; a relaunch does not rewrite them


def test_a_resume_may_ask_for_other_snapshots_but_not_for_other_results(kept):
    assert check_command_line([f"resume={kept}", "checkpoint.keep_frames=[128,512]"]) == 1
    with pytest.raises(ConfigError, match=r"drop ppo.total_frames=1280 \(allowed with resume: .*checkpoint.keep_fr"):
        check_command_line([f"resume={kept}", "ppo.total_frames=1280"])

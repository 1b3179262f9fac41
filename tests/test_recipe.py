"""The safe driver's recipe as one run (``+experiment=safe_driver``), at tiny frame counts: the warm start, the
teacher term on DAgger's dataset and the refit pass as the run's last phase; the pass is the ``safedrive.refit``
command's, a stop in it resumes to the unbroken run's policy, and ``ppo.lr_frames`` stops a longer schedule
partway, as that schedule's run would be at those frames."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import assert_same_state, compose_cfg, run_scalars, without_clock

from safedrive.agents import kickstart
from safedrive.agents.aggregate import from_state
from safedrive.common.errors import Stopped
from safedrive.config.checkpoint import load_checkpoint
from safedrive.refit import main as refit_main
from safedrive.training.trainer import FINISH, train

TINY = [
    "+experiment=safe_driver",
    "backend.num_envs=4",
    "env.config.duration=20",
    "ppo.total_frames=256",
    "ppo.lr_frames=384",
    "ppo.frames_per_batch=64",
    "ppo.minibatch_size=32",
    "ppo.num_epochs=2",
    "model.embed_sizes=[16,16]",
    "model.heads=2",
    "model.hidden_sizes=[16]",
    "variant.agent.warmup_frames=64",
    "variant.agent.kl_hold_frames=64",
    "variant.agent.kl_decay_frames=64",
    "variant.agent.aggregate=1000",
    "variant.agent.refit.epochs=2",
    "variant.agent.refit.minibatch=32",
    "checkpoint.keep_frames=[256]",
    "torch_threads=1",
    "logger=csv",
    "progress=false",
]


@pytest.fixture(scope="module")
def unbroken(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("recipe") / "unbroken"
    train(compose_cfg(*TINY), run)
    return run


def test_one_run_goes_through_every_phase_and_ends_with_the_refitted_driver(unbroken, tmp_path):
    state = load_checkpoint(unbroken / "checkpoint.pt")
    assert state["frames"] == 256 and state["complete"]
    warm = run_scalars(unbroken, "kickstart/warm")
    weight = run_scalars(unbroken, "kickstart/kl_weight")
    assert warm == {64: 1.0, 128: 0.0, 192: 0.0, 256: 0.0}  # the warm start, then PPO with the teacher term
    assert weight == {64: 0.0, 128: 50.0, 192: 50.0, 256: 5.0 + 45.0 * (1 - 64 / 64)}  # held 64, decayed over 64
    dataset = from_state(state["kickstart"]["aggregate"], torch.device("cpu"))
    assert len(dataset) == 256 and dataset.storage.max_size == 1000  # every state visited, in DAgger's dataset
    record = json.loads((unbroken / FINISH).read_text())
    assert len(record["epochs"]) == 2 and record["before"]["agreement"] <= 1.0
    # The last phase is the refit command's pass on the student before it (kept as the 256-frame snapshot).
    before = load_checkpoint(unbroken / "snapshots" / "256" / "checkpoint.pt")
    assert not before["complete"] and before["frames"] == 256
    assert any(not torch.equal(before["policy"][k], state["policy"][k]) for k in state["policy"])
    refit_main([str(unbroken / "snapshots" / "256"), str(tmp_path / "refit"), "--epochs", "2", "--minibatch", "32"])
    assert_same_state(load_checkpoint(tmp_path / "refit" / "checkpoint.pt")["policy"], state["policy"], "policy")
    assert json.loads((tmp_path / "refit" / "refit.json").read_text())["epochs"] == record["epochs"]


def test_a_stop_in_the_refit_resumes_to_the_unbroken_runs_driver(unbroken, tmp_path, monkeypatch):
    real = kickstart.refit

    def stopped(*args, **kwargs):  # Ctrl-C at the pass's third minibatch
        steps = []

        def step() -> None:
            steps.append(1)
            if len(steps) == 3:
                raise KeyboardInterrupt

        return real(*args[:5], step)

    run = tmp_path / "run"
    with monkeypatch.context() as patch:
        patch.setattr(kickstart, "refit", stopped)
        with pytest.raises(
            Stopped, match=f"stopped by SIGINT at 256 frames; the checkpoint of 256 frames is kept in {run}"
        ):
            train(compose_cfg(*TINY), run)
    kept = load_checkpoint(run / "checkpoint.pt")
    assert kept["frames"] == 256 and not kept["complete"] and not (run / FINISH).exists()
    assert train(compose_cfg(*TINY), run) == []  # the resumed job collects nothing: it runs the last phase again
    ends = [load_checkpoint(path / "checkpoint.pt") for path in (unbroken, run)]
    assert ends[1]["complete"]
    assert_same_state(ends[0]["policy"], ends[1]["policy"], "policy")
    assert without_clock(ends[0]["history"]) == without_clock(ends[1]["history"])
    assert json.loads((run / FINISH).read_text()) == json.loads((unbroken / FINISH).read_text())


def test_lr_frames_stops_a_longer_schedule_partway(unbroken, tmp_path):
    """The 256-frame run on the cosine of 384 frames trains at the rates of a 384-frame run's first 4 batches."""
    import math

    rates = run_scalars(unbroken, "optim/lr")
    lr = compose_cfg(*TINY).ppo.lr
    expected = {64 * (k + 1): lr * (1 + math.cos(math.pi * 64 * k / 384)) / 2 for k in range(4)}
    assert rates == pytest.approx(expected)


def test_its_student_before_the_pass_is_the_longer_schedules_snapshot(unbroken, tmp_path):
    """``driver_kickstart_swerve``, the headline's earlier form, trained the schedule's whole 384 frames and kept a
    snapshot at 256: the one run's student before its pass is that snapshot, weights and rows."""
    longer = [word for word in TINY if not word.startswith(("+experiment", "ppo.total_frames", "ppo.lr_frames"))]
    longer = [word for word in longer if not word.startswith("variant.agent.refit")]
    train(compose_cfg("+experiment=driver_kickstart_swerve", *longer, "ppo.total_frames=384"), tmp_path / "longer")
    snapshot = load_checkpoint(tmp_path / "longer" / "snapshots" / "256" / "checkpoint.pt")
    before = load_checkpoint(unbroken / "snapshots" / "256" / "checkpoint.pt")
    assert_same_state(snapshot["policy"], before["policy"], "policy")
    assert_same_state(snapshot["kickstart"], before["kickstart"], "kickstart")
    assert without_clock(snapshot["history"]) == without_clock(before["history"])


@pytest.mark.slow
def test_a_kill_in_the_refit_resumes_to_the_unbroken_runs_driver(tmp_path):
    """SIGKILL once the job's log says its last phase started (a pass of 400 epochs, so that the kill lands in it),
    then a new job in the directory: it ends with the driver of an unbroken run of the same config."""
    import os
    import signal
    import subprocess
    import sys
    import time

    longer = [
        *[word for word in TINY if not word.startswith("variant.agent.refit.epochs")],
        "variant.agent.refit.epochs=400",
    ]
    run = tmp_path / "killed"
    command = [sys.executable, "-m", "safedrive.train", *longer, f"hydra.run.dir={run}"]
    process = subprocess.Popen(command, env={**os.environ, "WANDB_SILENT": "true"}, stdout=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    try:
        while "last phase" not in ((run / "train.log").read_text() if (run / "train.log").is_file() else ""):
            assert process.poll() is None and time.monotonic() < deadline, "the job ended before its last phase"
            time.sleep(0.05)
        time.sleep(0.5)
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=600)
    kept = load_checkpoint(run / "checkpoint.pt")
    assert kept["frames"] == 256 and not kept["complete"] and not (run / FINISH).exists()
    train(compose_cfg(*longer), run)
    train(compose_cfg(*longer), tmp_path / "unbroken")
    ends = [load_checkpoint(path / "checkpoint.pt") for path in (tmp_path / "unbroken", run)]
    assert ends[1]["complete"] and len(json.loads((run / FINISH).read_text())["epochs"]) == 400
    assert_same_state(ends[0]["policy"], ends[1]["policy"], "policy")

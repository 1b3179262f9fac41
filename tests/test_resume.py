"""Kill -9 a real run after a checkpoint, resume it, and check frames, checkpoint and logs."""

from __future__ import annotations

import csv
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import Restored, assert_same_state, without_clock
from omegaconf import OmegaConf

from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint, rng_state, set_rng_state
from safedrive.config.cli import check_command_line
from safedrive.training.logs import truncate_csv, wandb_steps
from safedrive.training.recorder import repair_logs
from safedrive.training.trainer import train

BATCH = 64
TOTAL = 1280  # 20 batches of 64 frames, 4 envpool envs
RUN = [
    "backend.num_envs=4",
    "env.config.duration=20",
    f"ppo.total_frames={TOTAL}",
    f"ppo.frames_per_batch={BATCH}",
    "ppo.minibatch_size=32",
    "ppo.num_epochs=4",
    "progress=false",
]
ENV = {**os.environ, "WANDB_SILENT": "true"}
TIMEOUT = 600  # s: a run of a few seconds, on a loaded 2-core machine


def train_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "safedrive.train", *args]


def frames_in(path: Path) -> int:
    try:
        return load_checkpoint(path)["frames"]
    except (ConfigError, FileNotFoundError):
        return 0


@pytest.fixture(scope="module")
def killed(tmp_path_factory) -> tuple[Path, Path, int]:
    """A run killed with SIGKILL once its checkpoint holds at least 2 batches; and a copy made right then."""
    root = tmp_path_factory.mktemp("killed")
    run = root / "run"
    process = subprocess.Popen(train_command(*RUN, f"hydra.run.dir={run}"), cwd=root, env=ENV)
    deadline = time.monotonic() + TIMEOUT
    try:
        while frames_in(run / "checkpoint.pt") < 2 * BATCH:
            assert process.poll() is None and time.monotonic() < deadline, "the run ended before it could be killed"
            time.sleep(0.05)
    finally:
        process.send_signal(signal.SIGKILL)  # the kill under test, or the cleanup of a run that failed the wait
        process.wait(timeout=TIMEOUT)
    kept = frames_in(run / "checkpoint.pt")
    assert 2 * BATCH <= kept < TOTAL
    shutil.copytree(run, root / "snapshot")
    return run, root / "snapshot", kept


def steps_of(path: Path) -> list[int]:
    with path.open() as handle:
        return [int(row[0]) for row in csv.reader(handle)]


@pytest.mark.slow
def test_a_killed_run_resumes_to_the_same_total_with_whole_logs(killed):
    run, _, kept = killed
    result = subprocess.run(
        train_command(f"resume={run}"), cwd=run.parent, env=ENV, capture_output=True, text=True, timeout=TIMEOUT
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"resuming {run} from {kept} frames" in (run / "train.log").read_text()
    state = load_checkpoint(run / "checkpoint.pt")
    assert state["frames"] == TOTAL and state["complete"]
    assert {"policy", "critic", "optimizer", "config", "frames", "rng", "history"} <= set(state)
    assert set(state["rng"]) >= {"torch", "numpy", "python"}
    expected = list(range(BATCH, TOTAL + 1, BATCH))  # every batch once: increasing, no gap, no duplicate
    assert [step for step, _ in state["history"]] == expected
    for path in (run / "csv" / "scalars").rglob("*.csv"):
        assert steps_of(path) == expected, path
    assert wandb_steps(run) == expected  # the killed segment and the resumed one, as wandb sync sends them
    segments = sorted((run / "wandb").glob("offline-run-*"))
    assert len(segments) == 2 and len({s.name.rsplit("-", 1)[-1] for s in segments}) == 1  # one run id
    again = subprocess.run(
        train_command(f"resume={run}"), cwd=run.parent, env=ENV, capture_output=True, text=True, timeout=TIMEOUT
    )
    assert again.returncode == 0 and "already complete (1280 frames)" in (run / "train.log").read_text()
    assert steps_of(run / "csv" / "scalars" / "frames.csv") == expected


@pytest.mark.slow
def test_a_killed_run_resumes_with_what_it_saved_deterministically_after_its_unbroken_part(
    killed, tmp_path, monkeypatch
):
    """The resumed job holds the SIGKILLed run's checkpoint, tensor for tensor (weights, optimiser, RNG states), when
    it starts collecting; two resumes of it give the same run; the part before the kill is the unbroken run.
    After the kill the envs start new episodes (their simulator state is not saved, docs/resume.md), so the rest
    is compared with an unbroken run in tests/test_restore.py, on the same batches."""
    _, snapshot, kept = killed
    saved = load_checkpoint(snapshot / "checkpoint.pt")
    copies = [shutil.copytree(snapshot, tmp_path / name) for name in ("a", "b")]
    ends = []
    for copy in copies:
        restored = Restored().patch(monkeypatch)  # the real collector, the real envs
        train(OmegaConf.load(copy / "config.yaml"), copy)
        restored.assert_restored(saved)
        ends.append(load_checkpoint(copy / "checkpoint.pt"))
    first, second = ends
    assert_same_state(first["policy"], second["policy"], "policy")
    assert_same_state(first["optimizer"], second["optimizer"], "optimizer")
    assert without_clock(first["history"]) == without_clock(second["history"])
    monkeypatch.undo()
    cfg = OmegaConf.load(snapshot / "config.yaml")
    unbroken = list(enumerate(train(cfg, tmp_path / "unbroken")))
    before_kill = [(step, row) for step, row in first["history"] if step <= kept]
    assert len(before_kill) == kept // BATCH
    assert [row for _, row in without_clock(before_kill)] == [
        row for _, row in without_clock(unbroken[: len(before_kill)])
    ]


@pytest.mark.slow
def test_a_checkpoint_of_another_config_is_not_resumed(killed, tmp_path):
    _, snapshot, _ = killed
    run = shutil.copytree(snapshot, tmp_path / "run")
    cfg = OmegaConf.load(run / "config.yaml")
    cfg.ppo.lr = 1e-3
    with pytest.raises(ConfigError, match=r"holds a checkpoint of another config \(ppo.lr: 0.0003 there, 0.001 here\)"):
        train(cfg, run)


@pytest.mark.slow
def test_a_run_saved_before_ppo_compile_existed_resumes_both_ways(killed, tmp_path):
    """An older run's config.yaml and checkpoint lack ``ppo.compile``; it may differ on resume, so both resume."""
    _, snapshot, kept = killed
    run = shutil.copytree(snapshot, tmp_path / "run")
    saved = OmegaConf.load(run / "config.yaml")
    del saved.ppo["compile"]
    OmegaConf.save(saved, run / "config.yaml")
    state = load_checkpoint(run / "checkpoint.pt")
    del state["config"]["ppo"]["compile"]
    torch.save(state, run / "checkpoint.pt")
    assert check_command_line([f"resume={run}", "ppo.compile=false"]) == 1  # resume=<run>
    with pytest.raises(ConfigError, match=r"drop ppo\.lr=1"):
        check_command_line([f"resume={run}", "ppo.lr=1"])
    current = OmegaConf.merge(saved, {"ppo": {"compile": False}})
    rows = train(current, run)  # a relaunched sweep's job: the checkpoint of the same config continues
    assert len(rows) == (TOTAL - kept) // BATCH
    assert load_checkpoint(run / "checkpoint.pt")["config"]["ppo"]["compile"] is False


@pytest.mark.slow
def test_a_run_killed_before_its_first_checkpoint_cannot_be_resumed_and_starts_again(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    result = subprocess.run(
        train_command(f"resume={run}"), cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=TIMEOUT
    )
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: resume='{run}': no checkpoint.pt in {run}"


def test_a_pickled_object_in_a_checkpoint_is_refused(tmp_path):
    torch.save({"policy": {}, "config": {}, "frames": 0, "evil": Path("x")}, tmp_path / "checkpoint.pt")
    with pytest.raises(ConfigError, match="holds objects other than tensors and plain containers"):
        load_checkpoint(tmp_path / "checkpoint.pt")


def test_rng_states_round_trip():
    state = rng_state()
    draws = (torch.rand(3), np.random.rand(3), random.random())
    set_rng_state(state)
    again = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(draws[0], again[0]) and np.array_equal(draws[1], again[1]) and draws[2] == again[2]


class RecordingLogger:
    def __init__(self) -> None:
        self.rows: list[tuple[int, str | None]] = []

    def log_scalars(self, metrics, step, only=None):
        self.rows.append((step, only))


def test_log_repair_by_hand(tmp_path):
    csv_dir = tmp_path / "csv" / "scalars"
    (csv_dir / "train").mkdir(parents=True)
    (csv_dir / "frames.csv").write_text("64,64.0\n128,128.0\n")
    (csv_dir / "train" / "reward.csv").write_text("64,0.5\n128,0.6\n192,0.7\n")  # a row past the checkpoint
    truncate_csv(csv_dir, after=128)
    assert steps_of(csv_dir / "train" / "reward.csv") == [64, 128]
    (csv_dir / "frames.csv").write_text("64,64.0\n128,128.0\n19")  # the kill cut this row
    (csv_dir / "train" / "reward.csv").write_text("64,0.5\n128,0.6\n192,0.7\n")  # a row frames.csv lacks
    logger = RecordingLogger()
    logger.loggers = {"csv": None, "wandb": None}
    history = [(64, {}), (128, {}), (192, {}), (256, {})]
    assert repair_logs(tmp_path, history, logger) == 2 + 4  # CSV lacks 192 and 256; wandb holds nothing
    assert steps_of(csv_dir / "train" / "reward.csv") == [64, 128]  # the partial 192 row is gone
    assert (csv_dir / "frames.csv").read_text() == "64,64.0\n128,128.0\n"  # and the cut line
    assert logger.rows == [(64, "wandb"), (128, "wandb"), (192, "csv"), (192, "wandb"), (256, "csv"), (256, "wandb")]


def test_one_training_process_per_run_directory(tmp_path):
    from safedrive.config.resume import run_lock

    held = pytest.raises(ConfigError, match=f"{tmp_path} is in use: another process is training")
    with run_lock(tmp_path), held, run_lock(tmp_path):
        pass
    with run_lock(tmp_path):  # released with its holder
        pass


def test_a_complete_run_whose_logs_were_cut_is_repaired_on_relaunch(tmp_path):
    from conftest import TINY_ENVPOOL, compose_cfg

    cfg = compose_cfg(*TINY_ENVPOOL, "logger=csv")
    run = tmp_path / "run"
    train(cfg, run)
    csv_dir = run / "csv" / "scalars"
    whole = (csv_dir / "frames.csv").read_text()
    assert whole == "64,64.0\n128,128.0\n"
    shutil.rmtree(run / "csv")  # a kill between the final checkpoint and the log writes, or a user's rm
    assert train(cfg, run) == []  # already complete: nothing trained again
    assert (csv_dir / "frames.csv").read_text() == whole
    (csv_dir / "frames.csv").write_text("64,64.0\n12")  # the last row cut
    train(cfg, run)
    assert (csv_dir / "frames.csv").read_text() == whole


def test_a_second_trainer_is_refused_before_hydra_writes_its_record(tmp_path):
    from safedrive.config.cli import check_command_line
    from safedrive.config.resume import run_lock

    with run_lock(tmp_path), pytest.raises(ConfigError, match=f"{tmp_path} is in use"):
        check_command_line([f"hydra.run.dir={tmp_path}"])
    assert check_command_line([f"hydra.run.dir={tmp_path}"]) == 1  # free again

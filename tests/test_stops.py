"""How a run ends, as a user sees it: Ctrl-C and SIGTERM in one line with the shell's exit codes, a finished run's
own closing line, no TorchRL warning, and a refused relaunch that leaves the run's ``.hydra/`` record as it was."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from safedrive.common.errors import ConfigError
from safedrive.config.checkpoint import load_checkpoint

RUN = ["backend.num_envs=4", "ppo.frames_per_batch=256", "ppo.minibatch_size=128", "ppo.num_epochs=2"]
ENV = {**os.environ, "WANDB_SILENT": "true"}
TIMEOUT = 600  # s: each wait, on a loaded 2-core machine


def train(run_dir: Path, *overrides: str, **popen) -> subprocess.Popen:
    """The run as a terminal starts it: with Ctrl-C's default action, even where this test process inherited
    SIGINT ignored (a shell's background job), which its children would inherit in turn."""
    command = [sys.executable, "-m", "safedrive.train", *RUN, "logger=csv", f"hydra.run.dir={run_dir}", *overrides]
    popen.setdefault("preexec_fn", default_sigint)
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, **popen)


def default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def checkpoint_frames(run_dir: Path) -> int:
    try:
        return load_checkpoint(run_dir / "checkpoint.pt")["frames"]
    except (ConfigError, FileNotFoundError):
        return 0


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_with_one_line_and_the_shells_exit_code(signum, tmp_path):
    """Ctrl-C (SIGINT) and SIGTERM, each to its own run, once its checkpoint holds 2 batches."""
    run_dir = tmp_path / "run"
    process = train(run_dir, "ppo.total_frames=200000")
    deadline = time.monotonic() + TIMEOUT
    try:
        while checkpoint_frames(run_dir) < 512:
            assert process.poll() is None and time.monotonic() < deadline, "the run ended before it was stopped"
            time.sleep(0.05)
        process.send_signal(signum)
        _, err = process.communicate(timeout=TIMEOUT)
    finally:
        process.kill()  # a run that failed the wait; a stopped one is gone already
    name = signal.Signals(signum).name
    assert process.returncode == 128 + signum == {signal.SIGINT: 130, signal.SIGTERM: 143}[signum]
    assert "Traceback" not in err
    last = err.strip().splitlines()[-1]
    found = re.fullmatch(
        rf"stopped by {name} at (\d+) frames; the checkpoint of (\d+) frames is kept in {re.escape(str(run_dir))}; "
        rf"resume: python -m safedrive\.train resume={re.escape(str(run_dir))}",
        last,
    )
    assert found, last
    state = load_checkpoint(run_dir / "checkpoint.pt")
    assert int(found[2]) == state["frames"] >= 512 and int(found[1]) >= state["frames"] and not state["complete"]


@pytest.mark.slow
def test_a_finished_run_says_so_and_a_relaunch_of_another_config_leaves_its_record_as_it_was(tmp_path):
    run_dir = tmp_path / "run"
    out, err = train(run_dir, "ppo.total_frames=600").communicate(timeout=TIMEOUT)  # 600 frames: 3 batches of 256
    assert "not exactly divisible" not in err  # TorchRL's warning: the collector is asked for whole batches
    env_return = load_checkpoint(run_dir / "checkpoint.pt")["history"][-1][1]["train/env_return"]
    assert out.strip().splitlines()[-1] == (
        f"{run_dir}: 768 frames, env return {env_return:.1f} (last batch); "
        f"evaluate: python -m safedrive.evaluate {run_dir}"
    )
    assert "collecting 768 frames: ppo.total_frames=600 in whole batches of 256" in (run_dir / "train.log").read_text()

    record = {path.name: path.read_bytes() for path in (run_dir / ".hydra").iterdir()}
    relaunch = train(run_dir, "ppo.total_frames=600", "seed=7")
    _, err = relaunch.communicate(timeout=TIMEOUT)
    assert relaunch.returncode == 2
    assert err.strip() == (
        f"error: {run_dir} holds a checkpoint of another config (seed: 42 there, 7 here); "
        f"resume it with resume={run_dir} or train in another directory"
    )
    assert {path.name: path.read_bytes() for path in (run_dir / ".hydra").iterdir()} == record

"""Every bad input gets one line, and no fault loses data: checkpoints, the report's CSV logs, one-episode intervals.

Each case is a real file on disk; the checkpoints are small ones written by ``save_checkpoint``.
"""

from __future__ import annotations

import errno
import math
import os
import pickle
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from safedrive.analysis.runs import read_scalars
from safedrive.analysis.stats import mean_ci, ratio_ci
from safedrive.common.errors import ConfigError
from safedrive.common.metric_names import EVAL_METRICS
from safedrive.config import checkpoint
from safedrive.config.checkpoint import CHECKPOINT, CONFIG_KEYS, FORMAT, load_checkpoint, save_checkpoint
from safedrive.report import main as report_main

NAMED = {
    "env": {"charge_lane_changes": False},
    "variant": {"name": "baseline"},
    "model": {"name": "mlp", "closing": False},
    "ppo": {"lr_schedule": "constant", "lr_frames": None},
}
CONFIG = {key: NAMED.get(key, {}) for key in CONFIG_KEYS} | {"seed": 1, "seed_blocks": True}


def save_good(path: Path) -> bytes:
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(path, {"policy": {"weight": torch.arange(4000.0)}}, CONFIG, 64, history=[], complete=False)
    return path.read_bytes()


def one_line(error: pytest.ExceptionInfo, path: Path) -> str:
    message = str(error.value)
    assert "\n" not in message and str(path) in message, message
    return message


def test_a_saved_checkpoint_loads_and_carries_its_format(tmp_path):
    save_good(tmp_path / CHECKPOINT)
    state = load_checkpoint(tmp_path / CHECKPOINT)
    assert state["format"] == FORMAT and state["frames"] == 64 and state["config"] == CONFIG
    assert not list(tmp_path.glob(".*.tmp"))


def write_case(case: str, path: Path) -> None:
    """Puts at ``path`` a file (or a directory) that is not a checkpoint this safedrive reads."""
    if case == "directory":
        path.mkdir()
    elif case == "empty":
        path.write_bytes(b"")
    elif case in ("truncated", "cut_at_3_bytes"):
        whole = save_good(path)
        path.write_bytes(whole[: len(whole) // 2] if case == "truncated" else whole[:3])
    elif case == "tensor":
        torch.save(torch.zeros(3), path)
    elif case == "python_pickle":
        path.write_bytes(pickle.dumps(Fraction(1, 3)))
    elif case == "torch_object":
        torch.save({"policy": {}, "config": {}, "frames": 0, "evil": Fraction(1, 3)}, path)
    elif case == "another_program":
        torch.save({"weights": torch.zeros(3), "step": 5}, path)
    elif case == "text":
        path.write_text("frames: 64\n")
    elif case in ("no_format", "format_1"):
        save_good(path.with_name("good.pt"))
        state = load_checkpoint(path.with_name("good.pt"))
        if case == "no_format":
            del state["format"]
        else:
            state["format"] = 1
        torch.save(state, path)


CASES = {
    "directory": "is a directory, not a checkpoint file",
    "empty": "is empty, not a checkpoint",
    "truncated": "is not a readable checkpoint (cut short, or not a torch file): ",
    "cut_at_3_bytes": "or is not a torch file (pickle opcode 80); not loading it",
    "tensor": "is not a safedrive checkpoint: it holds a Tensor, not a dict",
    "python_pickle": "holds objects other than tensors and plain containers",
    "torch_object": "holds objects other than tensors and plain containers (fractions.Fraction); not loading it",
    "another_program": "is not a safedrive checkpoint: it lacks policy, config, frames",
    "text": "or is not a torch file (pickle opcode 102); not loading it",
    "no_format": f"was written by another safedrive version (format missing, this one reads {FORMAT})",
    "format_1": f"was written by another safedrive version (format 1, this one reads {FORMAT})",
}


@pytest.mark.parametrize("case", CASES)
def test_a_file_that_is_not_a_checkpoint_gets_one_line(case, tmp_path, recwarn):
    path = tmp_path / CHECKPOINT
    write_case(case, path)
    with pytest.raises(ConfigError) as error:
        load_checkpoint(path)
    message = one_line(error, path)
    assert message.startswith(str(path)) and CASES[case] in message, message
    assert not [w for w in recwarn if "torch" in w.filename]  # no warning block above the line


def test_an_unreadable_checkpoint_gets_one_line(tmp_path, monkeypatch):
    """The file's open refused, as a mode of 0 refuses it to a user (root reads it whatever its mode, so the refusal
    is the OS's error, raised by a patched ``Path.open`` for that one path)."""
    path = tmp_path / CHECKPOINT
    save_good(path)
    real_open = Path.open

    def refused(self: Path, *args: object, **kwargs: object) -> object:
        if self == path:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(self))
        return real_open(self, *args, **kwargs)

    monkeypatch.setattr(Path, "open", refused)
    with pytest.raises(ConfigError) as error:
        load_checkpoint(path)
    assert one_line(error, path) == f"cannot read the checkpoint {path}: Permission denied"


def test_the_evaluate_cli_prints_the_line_and_exits_2(tmp_path, capsys):
    from safedrive.evaluate import main

    write_case("truncated", tmp_path / CHECKPOINT)
    with pytest.raises(SystemExit) as info:
        main([str(tmp_path), "--episodes", "1"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and err.count("\n") == 1
    assert err.startswith(f"error: {tmp_path / CHECKPOINT} is not a readable checkpoint"), err


def assert_write_fault(path: Path, old: bytes | None, reason: str) -> None:
    with pytest.raises(ConfigError) as error:
        save_checkpoint(path, {"policy": {"weight": torch.ones(4000)}}, CONFIG, 128, history=[], complete=True)
    assert one_line(error, path) == f"cannot write the checkpoint {path}: {reason}"
    tmp = path.with_name(f".{path.name}.tmp")
    assert not tmp.exists() and not tmp.is_symlink()
    if old is not None:
        assert path.read_bytes() == old  # the last good checkpoint, byte for byte
        assert load_checkpoint(path)["frames"] == 64


def test_a_run_directory_under_a_file_gets_one_line(tmp_path):
    (tmp_path / "a_file").write_text("not a directory\n")
    assert_write_fault(tmp_path / "a_file" / "sub" / CHECKPOINT, None, "Not a directory")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_keeps_the_last_checkpoint(tmp_path):
    """A real ENOSPC: the temporary file is a link to /dev/full, where every write fails."""
    path = tmp_path / CHECKPOINT
    old = save_good(path)
    path.with_name(f".{CHECKPOINT}.tmp").symlink_to("/dev/full")
    assert_write_fault(path, old, "No space left on device")


def test_a_disk_that_fills_mid_write_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / CHECKPOINT
    old = save_good(path)

    def half_then_full(state, handle):
        handle.write(old[: len(old) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(torch, "save", half_then_full)
    assert_write_fault(path, old, "No space left on device")


def test_a_failed_fsync_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    path = tmp_path / CHECKPOINT
    old = save_good(path)

    def failing_fsync(fd):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(checkpoint.os, "fsync", failing_fsync)
    assert_write_fault(path, old, "Input/output error")


def test_a_bug_while_saving_is_not_hidden_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / CHECKPOINT
    old = save_good(path)
    monkeypatch.setattr(torch, "save", lambda state, handle: handle.write(b"x") and 1 / 0)
    with pytest.raises(ZeroDivisionError):
        save_checkpoint(path, {"policy": {}}, CONFIG, 128)
    assert path.read_bytes() == old and not path.with_name(f".{CHECKPOINT}.tmp").exists()


CURVES = ("episode_return", "env_return", "episode_length", "collisions_per_episode", "episodes")


def fake_run(root: Path, name: str, seed: int, tail: str = "", **changes) -> Path:
    """A run directory by hand: config.yaml and the CSV logs the report reads (no checkpoint, no eval)."""
    run = root / name
    config = {
        "variant": {"name": "baseline"},
        "seed": seed,
        "device": "cpu",
        "env": {"id": "highway-v0"},
        "ppo": {"lr": 0.0003},
    }
    for key, value in changes.items():
        section, _, leaf = key.partition("__")
        config[section] = {**config[section], leaf: value} if leaf else value
    (run / "csv" / "scalars" / "train").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(config), run / "config.yaml")
    for curve in CURVES:
        rows = "".join(f"{step},{seed + step / 64}\n" for step in (64, 128, 192, 256))
        (run / "csv" / "scalars" / "train" / f"{curve}.csv").write_text(rows + tail)
    return run


@pytest.mark.parametrize("tail", ["320,0.7", "3", "320,", "32"])
def test_a_csv_row_cut_by_a_kill_is_dropped(tail, tmp_path, capsys):
    fake_run(tmp_path / "sweep", "0_baseline_seed1", 1, tail)
    fake_run(tmp_path / "sweep", "1_baseline_seed2", 2)
    scalars = read_scalars(tmp_path / "sweep" / "0_baseline_seed1" / "csv" / "scalars")
    assert scalars["train/episode_length"] == {64: 2.0, 128: 3.0, 192: 4.0, 256: 5.0}
    report_main([str(tmp_path / "sweep"), "--out", str(tmp_path / "report")])
    captured = capsys.readouterr()
    assert captured.err == "" and "| PPO-Baseline | 1, 2 | 2 |" in captured.out


def test_the_report_keeps_the_recorders_rule_for_whole_rows(tmp_path):
    from safedrive.training.logs import whole_rows

    path = tmp_path / "m.csv"
    path.write_text("64,0.5\nbroken\n128,1e3\n192,0.7\n256,0.")
    assert read_scalars(tmp_path) == {"m": {step: float(line.split(",")[1]) for step, line in whole_rows(path)}}


@pytest.mark.slow
def test_the_report_imports_neither_torchrl_nor_envpool():
    result = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", "import safedrive.report"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0
    assert not [line for line in result.stderr.splitlines() if "torchrl" in line or "envpool" in line]


POOLED = {
    "another_lr": (
        {"ppo__lr": 0.001},
        "variant baseline pools runs whose configs differ in ppo.lr (0.0003 in {a}, 0.001 in {b}); "
        "its intervals mix configs",
    ),
    "a_key_more": (
        {"env__duration": 20},
        "variant baseline pools runs whose configs differ in env.duration (absent in {a}, 20 in {b}); "
        "its intervals mix configs",
    ),
    "same_seed": (
        {"seed": 1},
        "variant baseline pools 2 runs of seed 1 ({a}, {b}); its intervals count that seed more than once",
    ),
}


@pytest.mark.parametrize("case", POOLED)
def test_runs_pooled_into_one_variant_that_are_not_seeds_of_one_config_get_a_warning(case, tmp_path, capsys):
    changes, sentence = dict(POOLED[case][0]), POOLED[case][1]
    a = fake_run(tmp_path / "sweep", "0_baseline_seed1", 1)
    b = fake_run(tmp_path / "sweep", "1_baseline_seed2", changes.pop("seed", 2), **changes)
    report_main([str(tmp_path / "sweep"), "--out", str(tmp_path / "report")])
    sentence = sentence.format(a=a, b=b)
    assert capsys.readouterr().err == f"warning: {sentence}\n"
    assert f"**Warning:** {sentence}." in (tmp_path / "report" / "report.md").read_text()


def test_seeds_that_differ_only_in_seed_and_device_get_no_warning(tmp_path, capsys):
    fake_run(tmp_path / "sweep", "0_baseline_seed1", 1)
    fake_run(tmp_path / "sweep", "1_baseline_seed2", 2, device="cuda", progress=False)
    report_main([str(tmp_path / "sweep"), "--out", str(tmp_path / "report")])
    assert capsys.readouterr().err == ""
    assert "Warning" not in (tmp_path / "report" / "report.md").read_text()


def test_one_episode_has_no_interval_rather_than_a_zero_width_one():
    from safedrive.evaluate import table

    mean, low, high = mean_ci([5.0])
    assert mean == 5.0 and math.isnan(low) and math.isnan(high)
    ratio, low, high = ratio_ci(np.array([1.0]), np.array([2.0]))
    assert ratio == 0.5 and math.isnan(low) and math.isnan(high)
    assert ratio_ci(np.zeros(1), np.ones(1))[2] > 0  # no event: the Poisson bound still holds for one episode
    assert mean_ci([1.0, 1.0]) == (1.0, 1.0, 1.0)  # two values without spread: a true zero width
    metrics = {"mean": 5.0, "low": low, "high": high}
    result = {"run": "/x/run", "metrics": dict.fromkeys(EVAL_METRICS, metrics), "crashes": 0, "crash_attribution": {}}
    text = table([result | {"action_shares": {"IDLE": 1.0}}])
    assert "5 [nan, nan]" in text and "5 [5, 5]" not in text

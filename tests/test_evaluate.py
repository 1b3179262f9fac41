"""Evaluation of trained runs: eval.json with CIs, seeding, videos, and one-line errors on bad input."""

from __future__ import annotations

import json
import shutil

import imageio.v2 as imageio
import numpy as np
import pytest
import torch

from safedrive.analysis.video import record_videos
from safedrive.common.metric_names import EVAL_METRICS as METRICS
from safedrive.config.checkpoint import load_checkpoint
from safedrive.evaluate import main, summarize
from safedrive.policies.reference import load_actor, policy_shape


@pytest.mark.slow
def test_every_run_gets_an_eval_json_with_ci_bounds_around_the_mean(evaluated_sweep, capsys):
    sweep, results = evaluated_sweep
    runs = sorted(p for p in sweep.iterdir() if (p / "checkpoint.pt").is_file())
    assert len(results) == len(runs) == 6
    for run in runs:
        result = json.loads((run / "eval.json").read_text())
        assert set(result["metrics"]) == set(METRICS)
        for name, value in result["metrics"].items():
            assert value["low"] <= value["mean"] <= value["high"], (run.name, name, value)
        assert result["eval_seed"] == 12345 and result["train_seed"] == int(run.name[-1])
        assert result["episodes"] == 8 and result["policy"] == "deterministic" and result["frames"] == 128
        lengths = np.array(result["per_episode"]["episode_length"])
        assert lengths.size == 8 and np.all((lengths >= 1) & (lengths <= 20))
        assert result["metrics"]["episode_length"]["mean"] == pytest.approx(lengths.mean())
        rates = result["metrics"]["collision_rate"]
        assert rates["mean"] == pytest.approx(np.mean(np.array(result["per_episode"]["collisions"]) > 0))
        assert rates["low"] >= 0 and rates["high"] <= 1


def test_summary_by_hand():
    episodes = {
        "env_return": np.array([10.0, 20.0]),
        "episode_length": np.array([10.0, 40.0]),
        "collisions": np.array([1.0, 0.0]),
        "deviations": np.array([0.0, 0.0]),
        "speed_sum": np.array([250.0, 1000.0]),  # 25 m/s on both episodes
    }
    metrics = summarize(episodes, policy_frequency=2.0)  # 0.5 s per policy step
    assert metrics["distance"][0] == pytest.approx(312.5)  # mean of 250 / 2 and 1000 / 2
    assert metrics["mean_speed"][:3] == pytest.approx((25.0, 25.0, 25.0))
    assert metrics["collision_rate"][0] == 0.5 and metrics["deviation_rate"][0] == 0.0
    assert metrics["collisions_per_100km"][0] == pytest.approx(160.0)  # one collision in 625 m


@pytest.mark.slow
def test_the_evaluation_seed_decides_the_episodes(evaluated_sweep, tmp_path):
    sweep, results = evaluated_sweep
    run = shutil.copytree(sweep / "0_baseline_seed1", tmp_path / "run")  # the shared sweep keeps its eval.json
    again = main([str(run), "--episodes", "8", "--num-envs", "4"])[0]
    assert again["per_episode"] == results[0]["per_episode"]
    other = main([str(run), "--episodes", "8", "--num-envs", "4", "--seed", "7"])[0]
    assert other["per_episode"] != results[0]["per_episode"] and other["eval_seed"] == 7
    stochastic = main([str(run), "--episodes", "4", "--num-envs", "2", "--stochastic"])[0]
    assert stochastic["policy"] == "stochastic" and (run / "eval_stochastic.json").is_file()


@pytest.mark.slow
def test_a_video_decodes_to_moving_non_uniform_frames(evaluated_sweep, tmp_path):
    sweep, _ = evaluated_sweep
    state = load_checkpoint(sweep / "2_soft_seed1" / "checkpoint.pt")
    actor = load_actor(state, *policy_shape(state))
    cfg = {**state["config"], "env": {**state["config"]["env"], "id": "highway-fast-v0"}}
    cfg["env"]["config"] = {**cfg["env"]["config"], "duration": 4}
    [path] = record_videos(cfg, actor, 1, seed=3, out_dir=tmp_path)
    reader = imageio.get_reader(path)
    frames = np.stack([frame for frame in reader])  # list(reader) asks len(), which is inf
    assert reader.get_meta_data()["fps"] == 5  # highway-fast-v0 simulates at 5 Hz: real time
    assert frames.shape[1:] == (150, 600, 3) and len(frames) >= 5
    assert all(frame.std() > 5 for frame in frames)  # not one colour
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.5  # the scene moves


@pytest.mark.slow
def test_videos_are_logged_to_the_runs_offline_wandb_run(evaluated_sweep, monkeypatch, tmp_path):
    sweep, _ = evaluated_sweep
    run = tmp_path / "4_hard_seed1"
    shutil.copytree(sweep / run.name, run)
    before = sorted((run / "wandb").glob("offline-run-*"))
    monkeypatch.setenv("WANDB_SILENT", "true")
    import safedrive.analysis.video

    monkeypatch.setattr(safedrive.analysis.video, "make_env", _fast_env(safedrive.analysis.video.make_env))
    result = main([str(run), "--episodes", "2", "--num-envs", "2", "--video", "1"])[0]
    assert [p.split("/")[-1] for p in result["videos"]] == ["episode_0.mp4"]
    after = sorted((run / "wandb").glob("offline-run-*"))
    assert len(after) == len(before) + 1
    assert {p.name.rsplit("-", 1)[-1] for p in after} == {before[0].name.rsplit("-", 1)[-1]}  # same run id
    [new] = set(after) - set(before)
    assert any(new.glob("*.wandb"))


def _fast_env(make_env):
    def fast(env_cfg, *args, **kwargs):
        cfg = {**env_cfg, "id": "highway-fast-v0", "config": {**env_cfg["config"], "duration": 3}}
        return make_env(cfg, *args, **kwargs)

    return fast


@pytest.mark.slow
@pytest.mark.parametrize("case", ["empty", "not_a_dir", "no_config_keys", "wrong_shape", "not_safedrive"])
def test_bad_input_is_one_line_naming_what_is_missing_and_where(case, evaluated_sweep, tmp_path, capsys):
    sweep, _ = evaluated_sweep
    target = tmp_path / "run"
    target.mkdir()
    state = torch.load(sweep / "0_baseline_seed1" / "checkpoint.pt", weights_only=True)
    expected = {
        "empty": f"no checkpoint.pt in {target} or in its subdirectories",
        "not_a_dir": f"{target / 'nope'} is not a directory",
        "no_config_keys": "comes from an incompatible config: it lacks model",
        "wrong_shape": "incompatible config",
        "not_safedrive": "is not a safedrive checkpoint: it lacks policy",
    }[case]
    if case == "no_config_keys":
        torch.save(
            {**state, "config": {k: v for k, v in state["config"].items() if k != "model"}}, target / "checkpoint.pt"
        )
    elif case == "wrong_shape":
        env = state["config"]["env"]
        observation = {**env["config"]["observation"], "vehicles_count": 5}
        config = {**state["config"], "env": {**env, "config": {**env["config"], "observation": observation}}}
        torch.save({**state, "config": config}, target / "checkpoint.pt")
    elif case == "not_safedrive":
        torch.save({"weights": torch.zeros(3)}, target / "checkpoint.pt")
    path = target / "nope" if case == "not_a_dir" else target
    with pytest.raises(SystemExit) as info:
        main([str(path), "--episodes", "2"])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err and expected in err, err


def test_each_evaluation_names_its_file_and_a_shorter_one_says_what_it_replaces(tmp_path, capsys):
    from conftest import TINY_ENVPOOL, compose_cfg

    from safedrive.analysis.evaluation import EvalSetup, setup_name
    from safedrive.training.trainer import train

    run = tmp_path / "run"
    train(compose_cfg(*TINY_ENVPOOL, "logger=none"), run)
    main([str(run), "--episodes", "4", "--num-envs", "2"])
    out, err = capsys.readouterr()
    assert out.strip().splitlines()[-1] == f"wrote {run / 'eval.json'}" and "replacing" not in err
    main([str(run), "--episodes", "2", "--num-envs", "2"])
    out, err = capsys.readouterr()
    assert err.splitlines()[0] == f"replacing {run / 'eval.json'} (4 episodes) with an evaluation of 2"
    assert json.loads((run / "eval.json").read_text())["episodes"] == 2
    # A video run (gym backend) keeps its result apart from the full evaluation's.
    assert setup_name(EvalSetup(episodes=2, backend="gym", video=1)) == "eval_gym_video.json"
    assert setup_name(EvalSetup(episodes=2, video=1)) == "eval_video.json"


@pytest.mark.slow
def test_the_renderer_starts_without_printing_on_a_machine_without_sound_or_a_session():
    """Before a video, :func:`quiet_renderer`: pygame's start prints no ALSA or XDG_RUNTIME_DIR complaint (a fresh
    interpreter, since SDL starts once per process)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith(("SDL_", "XDG_RUNTIME_DIR"))}
    code = "from safedrive.analysis.video import quiet_renderer; quiet_renderer(); import pygame; pygame.init()"
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and "XDG_RUNTIME_DIR" not in result.stderr and "ALSA" not in result.stderr

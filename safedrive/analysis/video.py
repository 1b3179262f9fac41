"""Episode videos: highway-env renders offscreen (gym backend), imageio-ffmpeg writes the mp4."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import imageio.v2 as imageio
import numpy as np
from torchrl.envs import ExplorationType, set_exploration_type

from safedrive.envs.backends.gym import GymBackend
from safedrive.envs.factory import make_env
from safedrive.training.logs import wandb_run_id


class FrameRecorder:
    """Collects highway-env's frames, the intermediate simulation frames of each policy step included.

    highway-env hands every simulation frame to its "record video wrapper" through ``_capture_frame``;
    this object takes that place and keeps the frames in memory.
    """

    def __init__(self, raw_env: Any) -> None:
        self.env = raw_env
        self.frames: list[np.ndarray] = []
        self.frames_per_sec = 0  # set by highway-env; the mp4 plays in real time instead

    def _capture_frame(self) -> None:
        self.frames.append(np.asarray(self.env.render()))


def quiet_renderer() -> None:
    """SDL's dummy audio driver and its offscreen video driver, unless the user chose others: highway-env plays no
    sound and renders to a surface, and SDL's default drivers print ALSA's and XDG_RUNTIME_DIR's complaints on a
    machine without sound or a desktop session. (Its ``dummy`` video driver would render blank frames.)"""
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")


def record_videos(
    cfg: Mapping[str, Any], actor: Any, count: int, seed: int, out_dir: Path, stochastic: bool = False
) -> list[Path]:
    """Writes ``count`` episodes of ``actor`` on the plain task to ``out_dir/episode_<j>.mp4`` (seed ``seed + j``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    quiet_renderer()
    env = make_env(cfg["env"], GymBackend.evaluation(1), render_mode="rgb_array")
    raw = env.base_env._env.unwrapped
    paths = []
    exploration = ExplorationType.RANDOM if stochastic else ExplorationType.DETERMINISTIC
    try:
        for episode in range(count):
            recorder = FrameRecorder(raw)
            raw.set_record_video_wrapper(recorder)
            env.set_seed(seed + episode)
            td = env.reset()
            recorder._capture_frame()
            with set_exploration_type(exploration):
                env.rollout(
                    10_000,
                    actor,
                    tensordict=td,
                    auto_reset=False,
                    callback=lambda *_, rec=recorder: rec._capture_frame(),
                )
            path = out_dir / f"episode_{episode}.mp4"
            with imageio.get_writer(
                path, fps=raw.config["simulation_frequency"], codec="libx264", macro_block_size=2
            ) as writer:
                for frame in recorder.frames:
                    writer.append_data(frame)
            paths.append(path)
    finally:
        env.close()
    return paths


def log_videos_to_wandb(run_dir: Path, videos: list[Path], metrics: Mapping[str, Any], step: int) -> None:
    """Adds the videos and the evaluation means to the run's offline wandb run (same run id), at ``step``
    (the frames the policy was trained on: wandb's step in the training rows)."""
    import wandb

    run = wandb.init(
        dir=str(run_dir), mode="offline", id=wandb_run_id(run_dir), resume="allow", reinit="finish_previous"
    )
    try:
        run.log({f"eval/video_{j}": wandb.Video(str(path), format="mp4") for j, path in enumerate(videos)}, step=step)
        run.summary.update({f"eval/{name}": value["mean"] for name, value in metrics.items()})
    finally:
        run.finish()

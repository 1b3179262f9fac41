"""One training job, top to bottom: config -> env -> agent -> collector -> loggers and recorder -> loop.

The command line is ``python -m safedrive.train`` (:mod:`safedrive.train`), which checks every job
before any starts, then hands each job's config to :func:`train`.
"""

from __future__ import annotations

import json
import logging
import random
import signal
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase
from tqdm import tqdm

from safedrive.agents.guards import collected
from safedrive.agents.schedule import LearningRate
from safedrive.common.errors import NonFiniteError, Stopped, Terminated
from safedrive.config.checkpoint import CHECKPOINT, save_checkpoint, set_rng_state
from safedrive.config.resume import load_resume_state
from safedrive.config.schema import Config, check_config
from safedrive.config.variants import build_agent, build_transforms
from safedrive.envs.factory import make_env
from safedrive.training.loggers import make_logger
from safedrive.training.metrics import batch_metrics
from safedrive.training.recorder import Recorder, logs_missing, repair_logs
from safedrive.training.resources import cpu_budget
from safedrive.training.snapshots import keep_snapshots

log = logging.getLogger(__name__)
FINISH = "finish.json"  # the record of an agent's last phase


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def collector_seed(seed: int, frames: int, envs: int, blocks: bool = True) -> int:
    """The seed of a run's collector from ``frames`` on: ``(seed + frames) * envs`` (``seed_blocks``).

    EnvPool seeds env ``i`` with the seed it is given plus ``i``, so runs of seeds 1 and 2 seeded with 1 and 2
    would share all their envs but one. Scaled by the envs, each ``seed + frames`` owns a block of its own.
    ``blocks`` false gives ``seed + frames``, as runs saved before ``seed_blocks`` trained.

    Examples:
        >>> collector_seed(1, 0, 64), collector_seed(2, 0, 64), collector_seed(1, 1024, 64)
        (64, 128, 65600)
        >>> collector_seed(1, 1024, 64, blocks=False)
        1025
    """
    return (seed + frames) * envs if blocks else seed + frames


def make_collector(env_fn: Callable[[], EnvBase], policy: Any, run: Config, device: torch.device, frames: int) -> Any:
    """The backend's collector for the frames left; its envs are seeded by :func:`collector_seed`."""
    collector = run.backend.collector(
        env_fn,
        policy,
        frames_per_batch=run.ppo.frames_per_batch,
        total_frames=run.ppo.planned_frames - frames,  # whole batches: TorchRL would round up, with a warning
        policy_device=device,
        storing_device=device,
        env_device="cpu",
    )
    # The collector resets its envs when it is built; reseed, then reset again so that the
    # first batch already starts from seeded episodes.
    collector.set_seed(collector_seed(run.seed, frames, run.backend.batch[1], run.seed_blocks))
    collector.reset()
    return collector


def repair_complete(run_dir: Path, state: dict[str, Any], config: dict) -> None:
    """A complete run's logs, made whole from its checkpoint's rows if a kill or a user cut them."""
    history = state["history"]
    if logs_missing(run_dir, history, config["logger"]):
        logger = make_logger(config["logger"], run_dir, f"{config['variant']['name']}_seed{config['seed']}", config)
        try:
            log.info("re-logged %d rows that the loggers lacked", repair_logs(run_dir, history, logger))
        finally:
            logger.close()
    log.info("%s is already complete (%d frames)", run_dir, state["frames"])


def job_config(cfg: DictConfig, cpus: int) -> tuple[Config, dict[str, Any]]:
    """The checked config with its threads capped at the job's CPUs, and the plain config that is saved."""
    run = check_config(cfg)
    run.backend = run.backend.capped(cpus)
    run.torch_threads = min(run.torch_threads, cpus)
    return run, OmegaConf.to_container(OmegaConf.structured(run), resolve=True)


def env_shapes(env_fn: Callable[[], EnvBase]) -> tuple[int, int]:
    """The observation size and the number of actions of the env ``env_fn`` makes."""
    probe = env_fn()
    shapes = probe.observation_spec["observation"].shape[-1], probe.action_spec.space.n
    probe.close()
    return shapes


def batches(
    collector: Any, agent: Any, lr: LearningRate, recorder: Recorder, progress: tqdm, frames: int, run_dir: Path
) -> int:
    """Collect, update, record: the loop over the collector's batches; returns the frames collected. Each
    update trains at the rate ``lr`` gives the frames before its batch.

    A NaN or inf stops it with the frames collected when it showed (the batch in flight included), and the
    checkpoint kept; Ctrl-C or SIGTERM stops it as :class:`~safedrive.common.errors.Stopped`.
    """
    start, start_frames = time.perf_counter(), frames
    try:
        for data in collected(collector):
            lr.apply(agent.optimizer, frames)
            frames += data.numel()
            metrics = batch_metrics(data) | agent.update(data)
            collector.update_policy_weights_()
            metrics["perf/fps"] = (frames - start_frames) / (time.perf_counter() - start)
            metrics["frames"] = float(frames)
            recorder.record(frames, metrics)
            progress.update(data.numel())
            progress.set_postfix(env_return=metrics.get("train/env_return", float("nan")), refresh=False)
    except NonFiniteError as error:
        kept = "no checkpoint was written"
        if recorder.saved:
            kept = f"the last good checkpoint ({recorder.saved} frames) is kept"
        raise NonFiniteError(f"{error} at {frames} frames; stopped, {kept} in {run_dir}") from None
    except (KeyboardInterrupt, Terminated) as stop:
        raise Stopped(getattr(stop, "signum", signal.SIGINT), recorder.frames, recorder.saved, run_dir) from None
    return frames


def start_job(run: Config, cpus: int | None) -> torch.device:
    """Seeds the RNGs and caps torch's threads for the job; returns its device."""
    seed_everything(run.seed)
    torch.set_num_threads(run.torch_threads)
    log.info(
        "threads: torch %d, env %d (a budget of %s CPUs per job)", run.torch_threads, run.backend.env_threads, cpus
    )
    return resolve_device(run.device)


def train(cfg: DictConfig, run_dir: Path, cpus: int | None = None) -> list[dict[str, float]]:
    """Runs one training job (or continues it from ``run_dir``'s checkpoint); returns its new metric rows."""
    run, config = job_config(cfg, cpus or cpu_budget(None))
    state = load_resume_state(run_dir, config)
    if state is not None and state["complete"]:
        repair_complete(run_dir, state, config)
        return []
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(config, run_dir / "config.yaml")
    device = start_job(run, cpus)

    # Env: highway-env with the safety signals and the variant's transforms.
    env_fn = partial(make_env, config["env"], run.backend, build_transforms(config["variant"]))
    obs_dim, n_actions = env_shapes(env_fn)

    # Agent: the variant's (plain PPO: policy and value MLPs, GAE, ClipPPOLoss, Adam).
    agent = build_agent(config["variant"])
    agent.build(obs_dim, n_actions, run.ppo, run.model, device)

    # Resume: the agent's weights and optimiser, and the RNG states, from the checkpoint.
    frames, history = (0, []) if state is None else (state["frames"], state["history"])
    if state is not None:
        agent.load_state_dict(state)
        set_rng_state(state["rng"])
        log.info("resuming %s from %d frames", run_dir, frames)

    # Collector (none once the frames are in: a job stopped in the last phase), loggers (CSV and offline wandb in
    # the run directory) and the recorder between them.
    planned, per_batch = run.ppo.planned_frames, run.ppo.frames_per_batch
    collector = make_collector(env_fn, agent.collector_policy, run, device, frames) if frames < planned else None
    run_name = f"{run.variant.name}_seed{run.seed}"
    logger = make_logger(config["logger"], run_dir, run_name, config)
    if history:
        log.info("re-logged %d rows that the loggers lacked", repair_logs(run_dir, history, logger))
    log.info(
        "collecting %d frames: ppo.total_frames=%d in whole batches of %d", planned, run.ppo.total_frames, per_batch
    )

    def save(at: int, rows: list, complete: bool) -> None:
        save_checkpoint(run_dir / CHECKPOINT, agent.state_dict(), config, at, history=rows, complete=complete)

    def save_batch(at: int, rows: list, complete: bool) -> None:
        save(at, rows, complete and not agent.finishing)  # a run with a last phase is complete after it

    snapshots = partial(keep_snapshots, run_dir, keep_frames=run.checkpoint.keep_frames)
    recorder = Recorder(save_batch, logger, run.checkpoint.every_frames, planned, history, frames, snapshots)
    progress = tqdm(total=planned, initial=frames, unit="frames", desc=run_name, disable=not run.progress)
    try:
        if collector is not None:
            batches(collector, agent, LearningRate.of(run.ppo), recorder, progress, frames, run_dir)
    finally:
        progress.close()
        if collector is not None:
            collector.shutdown()
        logger.close()
    if agent.finishing:
        last_phase(agent, run, run_dir, partial(save, planned, recorder.rows, True))
    return recorder.new


def last_phase(agent: Any, run: Config, run_dir: Path, save: Callable[[], None]) -> None:
    """The agent's last phase once the frames are collected (the kickstart agent's refit pass), its record in
    ``finish.json``, then the complete checkpoint. A stop in it keeps the checkpoint of the last batch, from which
    the resumed job runs the whole phase again: it is deterministic, so it ends as an unbroken run's does."""
    planned = run.ppo.planned_frames
    log.info("last phase: %s", type(agent).__name__)
    bar = tqdm(total=agent.finish_steps(), unit="step", desc="last phase", disable=not run.progress)
    try:
        record = agent.finish(bar.update)
    except (KeyboardInterrupt, Terminated) as stop:
        raise Stopped(getattr(stop, "signum", signal.SIGINT), planned, planned, run_dir) from None
    finally:
        bar.close()
    (run_dir / FINISH).write_text(json.dumps(record, indent=2))
    save()

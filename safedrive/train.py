"""Train a PPO agent (baseline, soft or hard) on highway-env.

    python -m safedrive.train                                   # the paper's PPO-Baseline, seed 42
    python -m safedrive.train variant=soft,hard -m              # a Hydra sweep over variants
    python -m safedrive.train -m variant=baseline,soft,hard seed=1,2,3

Reads top to bottom: config -> env -> models -> collector -> GAE + ClipPPOLoss -> loggers -> loop.
"""

from __future__ import annotations

import logging
import random
import sys
import time
from collections.abc import Callable, Iterator
from functools import partial
from pathlib import Path
from typing import Any

import hydra
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE
from tqdm import tqdm

from safedrive.checkpoint import (
    load_resume_state,
    repair_logs,
    resume_config,
    run_lock,
    save_checkpoint,
    set_rng_state,
)
from safedrive.config import ConfigError, check_command_line, validate
from safedrive.envs import make_env
from safedrive.errors import NonFiniteError
from safedrive.guards import check_finite, check_loss, collected, compute_losses
from safedrive.loggers import make_logger
from safedrive.metrics import LOSS_METRICS, batch_metrics
from safedrive.models import make_actor, make_critic
from safedrive.resources import capped_threads, cpu_budget
from safedrive.runs import CHECKPOINT

log = logging.getLogger(__name__)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_collector(
    env_fn: Callable[[], EnvBase], policy: Any, cfg: DictConfig, device: torch.device, frames_done: int = 0
) -> Collector | MultiSyncCollector:
    """The env (gym: one env; envpool: a batch of envs) in this process, or gym env processes in lockstep.

    A resumed run collects the frames left, from envs seeded with ``seed + frames_done``.
    """
    common = dict(
        frames_per_batch=cfg.ppo.frames_per_batch,
        total_frames=cfg.ppo.total_frames - frames_done,
        policy_device=device,
        storing_device=device,
        env_device="cpu",
    )
    workers = cfg.backend.get("num_workers", 1)
    if workers == 1:
        collector = Collector(env_fn, policy, trust_policy=True, auto_register_policy_transforms=False, **common)
    else:
        collector = MultiSyncCollector([env_fn] * workers, policy, cat_results="stack", **common)
    # The collector resets its envs when it is built; reseed, then reset again so that the
    # first batch already starts from seeded episodes.
    collector.set_seed(cfg.seed + frames_done)
    collector.reset()
    return collector


def minibatches(data: TensorDictBase, size: int) -> Iterator[TensorDictBase]:
    """Shuffled minibatches that cover the flat batch once."""
    for index in torch.randperm(data.shape[0], device=data.device).split(size):
        yield data[index]


def ppo_update(
    data: TensorDictBase,
    loss_module: ClipPPOLoss,
    advantage: GAE,
    optimizer: torch.optim.Optimizer,
    ppo_cfg: DictConfig,
) -> dict[str, float]:
    """``num_epochs`` passes over the batch; advantages are recomputed at the start of each pass."""
    totals: dict[str, torch.Tensor] = {}
    updates = 0
    for _ in range(ppo_cfg.num_epochs):
        with torch.no_grad():
            flat = advantage(data).reshape(-1)
        for batch in minibatches(flat, ppo_cfg.minibatch_size):
            losses = compute_losses(loss_module, batch)
            loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            check_loss(loss, losses)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(loss_module.parameters(), ppo_cfg.max_grad_norm)
            optimizer.step()
            for key in LOSS_METRICS:
                if key in losses:
                    totals[key] = totals.get(key, 0.0) + losses[key].detach()
            updates += 1
    check_finite(loss_module, flat[: ppo_cfg.minibatch_size])
    means = {LOSS_METRICS[key]: float(total / updates) for key, total in totals.items()}
    means["optim/lr"] = optimizer.param_groups[0]["lr"]
    return means


def train(cfg: DictConfig, run_dir: Path, cpus: int | None = None) -> list[dict[str, float]]:
    """Runs one training job (or continues it from ``run_dir``'s checkpoint); returns its new metric rows."""
    validate(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    config = OmegaConf.to_container(cfg, resolve=True)
    state = load_resume_state(run_dir, config)
    if state is not None and state["complete"]:
        log.info("%s is already complete (%d frames)", run_dir, state["frames"])
        return []
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    seed_everything(cfg.seed)
    torch_threads, backend_cfg = capped_threads(cfg.torch_threads, config["backend"], cpus or cpu_budget(None))
    torch.set_num_threads(torch_threads)
    device = resolve_device(cfg.device)

    # Env: highway-env with the safety signals and the variant's transforms.
    env_fn = partial(make_env, config["env"], backend_cfg, config["variant"])
    probe = env_fn()
    obs_dim = probe.observation_spec["observation"].shape[-1]
    n_actions = probe.action_spec.space.n
    probe.close()

    # Models: separate policy and value MLPs.
    actor = make_actor(obs_dim, n_actions, cfg.model.hidden_sizes, cfg.model.activation).to(device)
    critic = make_critic(obs_dim, cfg.model.hidden_sizes, cfg.model.activation).to(device)

    # Advantage, loss, optimiser.
    advantage = GAE(gamma=cfg.ppo.gamma, lmbda=cfg.ppo.gae_lambda, value_network=critic, average_gae=False)
    loss_module = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=cfg.ppo.clip_epsilon,
        entropy_coeff=cfg.ppo.entropy_coeff,
        critic_coeff=cfg.ppo.critic_coeff,
        loss_critic_type=cfg.ppo.loss_critic_type,
        normalize_advantage=cfg.ppo.normalize_advantage,
    )
    optimizer = torch.optim.Adam(loss_module.parameters(), lr=cfg.ppo.lr)
    modules = {"policy": actor, "critic": critic, "optimizer": optimizer}

    # Resume: weights, optimiser and RNG states from the checkpoint.
    frames = 0
    if state is not None:
        for name, module in modules.items():
            module.load_state_dict(state[name])
        set_rng_state(state["rng"])
        frames = state["frames"]
        log.info("resuming %s from %d frames", run_dir, frames)
    log.info(
        "threads: torch %d, env %s (a budget of %s CPUs per job)",
        torch_threads,
        backend_cfg.get("num_threads", 1),
        cpus,
    )

    # Collector, then loggers (CSV and offline wandb in the run directory).
    collector = make_collector(env_fn, actor, cfg, device, frames)
    run_name = f"{cfg.variant.name}_seed{cfg.seed}"
    logger = make_logger(cfg.logger, run_dir, run_name, config)
    rows: list[tuple[int, dict[str, float]]] = [] if state is None else list(state["history"])
    if rows:
        log.info("re-logged %d rows that the loggers lacked", repair_logs(run_dir, rows, logger))

    history: list[dict[str, float]] = []
    pending: list[tuple[int, dict[str, float]]] = []
    saved = frames
    planned = -(-cfg.ppo.total_frames // cfg.ppo.frames_per_batch) * cfg.ppo.frames_per_batch  # whole batches
    progress = tqdm(total=planned, initial=frames, unit="frames", desc=run_name, disable=not cfg.progress)
    start, start_frames = time.perf_counter(), frames
    try:
        for data in collected(collector):
            frames += data.numel()
            metrics = batch_metrics(data)
            metrics |= ppo_update(data, loss_module, advantage, optimizer, cfg.ppo)
            collector.update_policy_weights_()
            metrics["perf/fps"] = (frames - start_frames) / (time.perf_counter() - start)
            metrics["frames"] = float(frames)
            history.append(metrics)
            pending.append((frames, metrics))
            if frames - saved >= cfg.checkpoint.every_frames or frames >= planned:
                rows += pending
                save_checkpoint(run_dir / CHECKPOINT, modules, config, frames, history=rows, complete=frames >= planned)
                for step, row in pending:  # only once the checkpoint covers them
                    logger.log_scalars(row, step=step)
                pending, saved = [], frames
            progress.update(data.numel())
            progress.set_postfix(
                env_return=metrics.get("train/env_return", float("nan")),
                length=metrics.get("train/episode_length", float("nan")),
                refresh=False,
            )
    except NonFiniteError as error:
        kept = f"the last good checkpoint ({saved} frames) is kept" if saved else "no checkpoint was written"
        raise NonFiniteError(f"{error} at {frames} frames; stopped, {kept} in {run_dir}") from None
    finally:
        progress.close()
        collector.shutdown()
        logger.close()
    return history


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    hydra_cfg = HydraConfig.get()
    run_dir = Path(cfg.resume) if cfg.resume is not None else Path(hydra_cfg.runtime.output_dir)
    try:
        if cfg.resume is not None:
            cfg = resume_config(cfg, run_dir)
        with run_lock(run_dir):
            train(cfg, run_dir, cpu_budget(OmegaConf.to_container(hydra_cfg.launcher, resolve=True)))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    except NonFiniteError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(3)


def cli() -> None:
    """Checks every job's config (one line on the first bad one), then hands over to Hydra."""
    try:
        check_command_line(sys.argv[1:])
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    main()


if __name__ == "__main__":
    cli()

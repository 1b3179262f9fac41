"""Train a PPO agent (baseline, soft or hard) on highway-env.

    python -m safedrive.train                                   # the paper's PPO-Baseline, seed 42
    python -m safedrive.train variant=soft,hard -m              # a Hydra sweep over variants
    python -m safedrive.train -m variant=baseline,soft,hard seed=1,2,3

Reads top to bottom: config -> env -> models -> collector -> GAE + ClipPPOLoss -> loggers -> loop.
"""

from __future__ import annotations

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

from safedrive.config import ConfigError, check_group_choices, validate
from safedrive.envs import make_env
from safedrive.loggers import make_logger
from safedrive.metrics import batch_metrics
from safedrive.models import make_actor, make_critic

LOSS_METRICS = {
    "loss_objective": "loss/objective",
    "loss_critic": "loss/critic",
    "loss_entropy": "loss/entropy",
    "entropy": "loss/policy_entropy",
    "kl_approx": "loss/kl_approx",
    "clip_fraction": "loss/clip_fraction",
}


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def make_collector(
    env_fn: Callable[[], EnvBase], policy: Any, cfg: DictConfig, device: torch.device
) -> Collector | MultiSyncCollector:
    """The env (gym: one env; envpool: a batch of envs) in this process, or gym env processes in lockstep."""
    common = dict(
        frames_per_batch=cfg.ppo.frames_per_batch,
        total_frames=cfg.ppo.total_frames,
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
    collector.set_seed(cfg.seed)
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
            losses = loss_module(batch)
            loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(loss_module.parameters(), ppo_cfg.max_grad_norm)
            optimizer.step()
            for key in LOSS_METRICS:
                if key in losses:
                    totals[key] = totals.get(key, 0.0) + losses[key].detach()
            updates += 1
    means = {LOSS_METRICS[key]: float(total / updates) for key, total in totals.items()}
    means["optim/lr"] = optimizer.param_groups[0]["lr"]
    return means


def save_checkpoint(path: Path, actor: Any, critic: Any, optimizer: Any, cfg: DictConfig, frames: int) -> None:
    state = {
        "policy": actor.state_dict(),
        "critic": critic.state_dict(),
        "optimizer": optimizer.state_dict(),
        "config": OmegaConf.to_container(cfg, resolve=True),
        "frames": frames,
    }
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)


def train(cfg: DictConfig, run_dir: Path) -> list[dict[str, float]]:
    """Runs one training job and returns its per-iteration metrics."""
    validate(cfg)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / "config.yaml", resolve=True)
    seed_everything(cfg.seed)
    torch.set_num_threads(cfg.torch_threads)
    device = resolve_device(cfg.device)

    # Env: highway-env with the safety signals and the variant's transforms.
    env_cfg = OmegaConf.to_container(cfg.env, resolve=True)
    backend_cfg = OmegaConf.to_container(cfg.backend, resolve=True)
    variant_cfg = OmegaConf.to_container(cfg.variant, resolve=True)
    env_fn = partial(make_env, env_cfg, backend_cfg, variant_cfg)
    probe = env_fn()
    obs_dim = probe.observation_spec["observation"].shape[-1]
    n_actions = probe.action_spec.space.n
    probe.close()

    # Models: separate policy and value MLPs.
    actor = make_actor(obs_dim, n_actions, cfg.model.hidden_sizes, cfg.model.activation).to(device)
    critic = make_critic(obs_dim, cfg.model.hidden_sizes, cfg.model.activation).to(device)

    # Collector, advantage, loss, optimiser.
    collector = make_collector(env_fn, actor, cfg, device)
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

    # Loggers: CSV and offline wandb in the run directory.
    run_name = f"{cfg.variant.name}_seed{cfg.seed}"
    logger = make_logger(cfg.logger, run_dir, run_name, OmegaConf.to_container(cfg, resolve=True))

    history: list[dict[str, float]] = []
    frames = 0
    batches = -(-cfg.ppo.total_frames // cfg.ppo.frames_per_batch)  # the collector completes the last batch
    progress = tqdm(total=batches * cfg.ppo.frames_per_batch, unit="frames", desc=run_name, disable=not cfg.progress)
    start = time.perf_counter()
    try:
        for data in collector:
            frames += data.numel()
            metrics = batch_metrics(data)
            metrics |= ppo_update(data, loss_module, advantage, optimizer, cfg.ppo)
            collector.update_policy_weights_()
            metrics["perf/fps"] = frames / (time.perf_counter() - start)
            metrics["frames"] = float(frames)
            logger.log_scalars(metrics, step=frames)
            history.append(metrics)
            progress.update(data.numel())
            progress.set_postfix(
                env_return=metrics.get("train/env_return", float("nan")),
                length=metrics.get("train/episode_length", float("nan")),
                refresh=False,
            )
        save_checkpoint(run_dir / "checkpoint.pt", actor, critic, optimizer, cfg, frames)
    finally:
        progress.close()
        collector.shutdown()
        logger.close()
    return history


@hydra.main(config_path="../conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        train(cfg, Path(HydraConfig.get().runtime.output_dir))
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


def cli() -> None:
    try:
        check_group_choices(sys.argv[1:])
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    main()


if __name__ == "__main__":
    cli()

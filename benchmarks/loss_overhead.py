"""What one PPO minibatch costs: TorchRL's ``ClipPPOLoss``, the same loss compiled, and the floor's plain torch.

    python benchmarks/loss_overhead.py                 # 300 minibatches each, 3 rounds (about 1 minute)
    python benchmarks/loss_overhead.py --rounds 1      # a quick look

All three compute the clipped surrogate and the value loss of the paper's PPO (Table 1 networks, a
256-sample minibatch, standardised advantages, one torch thread) on the same minibatch:

- ``ClipPPOLoss``: the pipeline's loss, as ``safedrive.agents.ppo`` builds it (no entropy term at
  ``entropy_coeff`` 0, no explained variance);
- ``ClipPPOLoss, compiled``: the same module after ``.compile()`` (``ppo.compile=true``); its compile time
  is printed first;
- ``plain torch``: the floor's loss (``benchmarks/floor.py``), on the same networks' weights.

Each is timed for the forward pass alone and for forward plus backward, in interleaved rounds; the
medians over all rounds and the ratios to plain torch are printed.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDict
from torch.distributions import Categorical
from torchrl.objectives import ClipPPOLoss

from safedrive.agents.ppo import ppo_loss
from safedrive.config.cli import composed
from safedrive.models.networks import make_actor, make_critic

OBS_DIM, N_ACTIONS, MINIBATCH = 70, 5, 256


def pipeline_loss(ppo: Any, model: Any) -> ClipPPOLoss:
    """The loss module as ``safedrive.agents.ppo.PPOAgent.build`` makes it (before ``ppo.compile``)."""
    actor = make_actor(OBS_DIM, N_ACTIONS, model)
    return ppo_loss(actor, make_critic(OBS_DIM, model), ppo)


def minibatch() -> TensorDict:
    return TensorDict(
        {
            "observation": torch.randn(MINIBATCH, OBS_DIM),
            "action": torch.randint(N_ACTIONS, (MINIBATCH,)),
            "action_log_prob": torch.full((MINIBATCH,), -1.6),
            "advantage": torch.randn(MINIBATCH, 1),
            "value_target": torch.randn(MINIBATCH, 1),
            "state_value": torch.randn(MINIBATCH, 1),
        },
        [MINIBATCH],
    )


def plain_loss(loss: ClipPPOLoss, ppo: Any) -> Callable[[TensorDict], torch.Tensor]:
    """The floor's clipped surrogate and value loss, on the pipeline loss's own networks."""
    actor_net, critic_net = loss.actor_network.module[0].module, loss.critic_network.module
    low, high = 1 - ppo.clip_epsilon, 1 + ppo.clip_epsilon

    def forward(td: TensorDict) -> torch.Tensor:
        adv = td["advantage"].squeeze(-1)
        adv = (adv - adv.mean()) / adv.std().clamp_min(1e-6)
        log_prob = Categorical(logits=actor_net(td["observation"])).log_prob(td["action"])
        ratio = (log_prob - td["action_log_prob"]).exp()
        policy = -torch.min(ratio * adv, ratio.clamp(low, high) * adv).mean()
        value = (critic_net(td["observation"]) - td["value_target"]).pow(2).mean()
        return policy + ppo.critic_coeff * value

    return forward


def summed(loss: ClipPPOLoss) -> Callable[[TensorDict], torch.Tensor]:
    def forward(td: TensorDict) -> torch.Tensor:
        out = loss(td)
        return out["loss_objective"] + out["loss_critic"]

    return forward


def timed(fn: Callable[[TensorDict], torch.Tensor], td: TensorDict, calls: int, backward: bool) -> list[float]:
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        value = fn(td)
        if backward:
            value.backward()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=300, help="minibatches per measurement")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    args = parser.parse_args()
    if args.calls < 1 or args.rounds < 1:
        parser.error("--calls and --rounds must be positive")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = composed([])
    eager = pipeline_loss(cfg.ppo, cfg.model)
    compiled = pipeline_loss(cfg.ppo, cfg.model)
    compiled.load_state_dict(eager.state_dict())
    compiled.compile()
    td = minibatch()
    start = time.perf_counter()
    summed(compiled)(td).backward()
    print(f"compile (forward and backward, first call): {time.perf_counter() - start:.1f} s")

    losses = {"ClipPPOLoss": summed(eager), "ClipPPOLoss, compiled": summed(compiled)}
    losses["plain torch"] = plain_loss(eager, cfg.ppo)
    times: dict[tuple[str, bool], list[float]] = {}
    for _ in range(args.rounds):
        for backward in (False, True):
            for name, fn in losses.items():
                times.setdefault((name, backward), []).extend(timed(fn, td, args.calls, backward))

    print(f"\n| per minibatch of {MINIBATCH} (median, ms) | forward | / plain | forward + backward | / plain |")
    print("|---|---|---|---|---|")
    plain = {b: statistics.median(times[("plain torch", b)]) for b in (False, True)}
    for name in losses:
        cells = []
        for backward in (False, True):
            median = statistics.median(times[(name, backward)])
            cells += [f"{median * 1e3:.3f}", f"{median / plain[backward]:.2f}x"]
        print(f"| {name} | " + " | ".join(cells) + " |")
    per_batch = cfg.ppo.num_epochs * cfg.ppo.frames_per_batch // cfg.ppo.minibatch_size
    gap = statistics.median(times[("ClipPPOLoss", True)]) - plain[True]
    print(f"\nClipPPOLoss over plain torch, forward + backward: {gap * 1e3:.3f} ms per minibatch, {per_batch}")
    print(f"minibatches per batch: {gap * per_batch * 1e3:.0f} ms per batch of {cfg.ppo.frames_per_batch} frames")


if __name__ == "__main__":
    main()

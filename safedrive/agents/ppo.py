"""The PPO agent: separate policy and value MLPs, GAE advantages and TorchRL's ``ClipPPOLoss``.

A variant's ``agent`` node names the agent class (this one unless it says otherwise). The agent is
built in two steps: ``PPOAgent(**hyperparameters)`` (cheap, checks them: the config check does this)
and :meth:`PPOAgent.build` (the networks, the loss and the optimiser, once the env's shapes are known).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from safedrive.agents.guards import check_finite, check_loss, compute_losses
from safedrive.common.metric_names import LOSS_METRICS
from safedrive.models.networks import make_actor, make_critic, model_keys, update_norms

# What ClipPPOLoss and a cost critic read from a minibatch; the batch's other entries are not indexed.
LOSS_INPUTS = (
    "observation",
    "action",
    "action_log_prob",
    "advantage",
    "value_target",
    "state_value",
    "cost_value_target",
    "teacher_action",
    "shield_target",
    "shielded_step",
)


def adam(params: Any, lr: float) -> torch.optim.Adam:
    """Adam with its fused kernel (one kernel for all parameters; measured faster here than the default)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def minibatches(data: TensorDictBase, size: int) -> Iterator[TensorDictBase]:
    """Shuffled minibatches that cover the flat batch once: one shuffle, then contiguous slices of it."""
    shuffled = data[torch.randperm(data.shape[0], device=data.device)]
    for start in range(0, data.shape[0], size):
        yield shuffled[start : start + size]


def policy_entropy(actor: Any, data: TensorDictBase) -> dict[str, torch.Tensor]:
    """The policy's mean entropy on a batch, for the logs, when the loss has no entropy term.

    With ``ppo.entropy_coeff`` 0 the term would add nothing to the gradient, and its graph costs time in every
    minibatch, so the entropy is measured here, once per batch, and the (zero) loss term is logged beside it.
    """
    with torch.no_grad():
        entropy = actor.get_dist(data.select("observation")).entropy().mean()
    return {"entropy": entropy, "loss_entropy": torch.zeros(())}


def ppo_update(
    data: TensorDictBase,
    loss_module: ClipPPOLoss,
    advantage: Callable[[TensorDictBase], TensorDictBase],
    optimizer: torch.optim.Optimizer,
    ppo_cfg: Any,
    extra_loss: Callable[[TensorDictBase], dict[str, torch.Tensor]] | None = None,
) -> dict[str, float]:
    """``num_epochs`` passes over the batch, in shuffled minibatches.

    ``advantage`` writes the advantages into the batch: at the start of each pass, or once per batch with
    ``ppo.recompute_advantage=false``. ``extra_loss`` adds loss terms of the agent's own (``loss_<name>``).
    """
    values: dict[str, list[torch.Tensor]] = {}
    for epoch in range(ppo_cfg.num_epochs):
        if epoch == 0 or ppo_cfg.recompute_advantage:
            with torch.no_grad():
                flat = advantage(data).reshape(-1).select(*LOSS_INPUTS, strict=False)  # fewer keys to index
        for batch in minibatches(flat, ppo_cfg.minibatch_size):
            losses = compute_losses(loss_module, batch)
            if extra_loss is not None:
                losses.update(extra_loss(batch))
            loss = sum(value for key, value in losses.items() if key.startswith("loss_"))
            check_loss(loss, losses)
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(optimizer.param_groups[0]["params"], ppo_cfg.max_grad_norm, foreach=True)
            optimizer.step()
            for key, value in losses.items():
                if key in LOSS_METRICS or key.startswith("loss_"):
                    values.setdefault(key, []).append(value.detach())
    check_finite(loss_module, flat[: ppo_cfg.minibatch_size])
    if not loss_module.entropy_bonus:
        values |= {key: [value] for key, value in policy_entropy(loss_module.actor_network, flat).items()}
    means = {
        LOSS_METRICS.get(key, f"loss/{key.removeprefix('loss_')}"): float(torch.stack(v).mean())
        for key, v in values.items()
    }
    means["optim/lr"] = optimizer.param_groups[0]["lr"]
    return means


def gae(gamma: float, lmbda: float, critic: Any, model: Any) -> GAE:
    """TorchRL's GAE with ``critic``. For an attention model it calls the critic on the steps and on the next
    steps one after the other: under ``vmap`` (the default), CPU attention falls back to a slow loop."""
    attention = model_keys(model)["name"] == "attention"
    return GAE(gamma=gamma, lmbda=lmbda, value_network=critic, average_gae=False, deactivate_vmap=attention)


def ppo_loss(actor: Any, critic: Any, ppo: Any) -> ClipPPOLoss:
    """TorchRL's ``ClipPPOLoss`` with the ``ppo`` group's coefficients, set up for the update loop above."""
    loss = ClipPPOLoss(
        actor_network=actor,
        critic_network=critic,
        clip_epsilon=ppo.clip_epsilon,
        entropy_coeff=ppo.entropy_coeff,
        critic_coeff=ppo.critic_coeff,
        loss_critic_type=ppo.loss_critic_type,
        normalize_advantage=ppo.normalize_advantage,
        functional=False,  # the networks are called as they are (no functional copies of their parameters)
        entropy_bonus=ppo.entropy_coeff > 0,  # at 0 the term adds nothing: the entropy is logged per batch
    )
    loss.log_explained_variance = False  # not logged; it costs two variances per minibatch
    return loss


class PPOAgent:
    """PPO with the ``ppo`` config group's hyperparameters (the paper's agent); it takes no keys of its own."""

    def build(self, obs_dim: int, n_actions: int, ppo: Any, model: Any, device: torch.device) -> None:
        """Makes the policy, the critic, GAE, the loss and the optimiser."""
        self.ppo = ppo
        self.actor = make_actor(obs_dim, n_actions, model).to(device)
        self.critic = make_critic(obs_dim, model).to(device)
        self.advantage = gae(ppo.gamma, ppo.gae_lambda, self.critic, model)
        self.loss_module = ppo_loss(self.actor, self.critic, ppo)
        if ppo.compile:
            self.loss_module.compile()  # in place: compiled on its first call, the same module otherwise
        self.optimizer = adam(self.loss_module.parameters(), ppo.lr)

    @property
    def collector_policy(self) -> Any:
        """What the collector runs: the actor (an agent that steers the collection otherwise says so here)."""
        return self.actor

    @property
    def modules(self) -> dict[str, Any]:
        """What the checkpoint saves and a resume restores, by name."""
        return {"policy": self.actor, "critic": self.critic, "optimizer": self.optimizer}

    def update(self, data: TensorDictBase) -> dict[str, float]:
        """One PPO update on a collected batch; returns the loss metrics."""
        metrics = self.ppo_step(data)
        self.update_norms(data)
        return metrics

    def ppo_step(
        self, data: TensorDictBase, extra_loss: Callable[[TensorDictBase], dict[str, torch.Tensor]] | None = None
    ) -> dict[str, float]:
        """The PPO passes over a batch (:func:`ppo_update`), with an agent's own loss terms in ``extra_loss``.
        An agent that changes the advantage or adds its own terms overrides this; one that wraps PPO, such as
        the kickstart agent, calls it, so that the two compose."""
        return ppo_update(data, self.loss_module, self.advantage, self.optimizer, self.ppo, extra_loss)

    def update_norms(self, data: TensorDictBase) -> None:
        """With ``model.obs_norm``: the batch's observations into the running statistics, after the update (so
        that the batch was collected and trained on with the same ones)."""
        update_norms([m for m in self.modules.values() if isinstance(m, torch.nn.Module)], data["observation"])

    @property
    def finishing(self) -> bool:
        """Whether the agent has a last phase once the run's frames are collected (:meth:`finish`); PPO has none."""
        return False

    def finish(self, step: Callable[[], None] = lambda: None) -> dict[str, Any] | None:
        """The last phase (an agent with one says so in :attr:`finishing`), ``step`` called as it goes; returns its
        record, which the run keeps in ``finish.json``."""
        return None

    def finish_steps(self) -> int:
        """The steps :meth:`finish` calls ``step`` for: its progress bar's total."""
        return 0

    def state_dict(self) -> dict[str, Any]:
        return {name: module.state_dict() for name, module in self.modules.items()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        for name, module in self.modules.items():
            module.load_state_dict(state[name])

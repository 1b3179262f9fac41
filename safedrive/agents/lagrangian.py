"""PPO-Lagrangian for the discrete meta-actions: a cost critic, its own GAE, and a Lagrange multiplier.

The variant (``conf/variant/lagrangian.yaml``) adds a per-step ``cost`` (:class:`transforms.SafetyCost`)
and its per-episode sum ``episode_cost`` to the env; this agent then:

- learns a cost critic ``V_c`` (the value critic's shape) on ``cost``, with its own GAE
  (``cost_gamma``, ``cost_lambda``), its loss ``loss_cost_critic`` added with ``ppo.critic_coeff``;
- trains the policy with TorchRL's ``ClipPPOLoss`` on ``A = (A_r - lambda * A_c) / (1 + lambda)``, where
  ``A_r`` is normalised over the batch and ``A_c`` only centred (ClipPPOLoss's own normalisation is off);
- updates ``lambda`` (:class:`~safedrive.agents.multiplier.Lagrange`) once per batch from the batch's mean
  episodic cost against ``cost_limit`` (a per-episode budget: 0.1 reads "at most 10% of episodes crash").
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from tensordict import TensorDictBase

from safedrive.agents.multiplier import Lagrange
from safedrive.agents.ppo import PPOAgent, adam, gae, ppo_update
from safedrive.models.networks import make_critic
from transforms.args import NON_NEGATIVE, UNIT_OPEN_LOW, ArgumentError, check


class LagrangianAgent(PPOAgent):
    """PPO-Lagrangian: the hyperparameters of the cost critic and of the multiplier.

    Args:
        cost_limit: the per-episode cost budget ``d``, >= 0.
        cost_gamma: the cost GAE's discount, in (0, 1].
        cost_lambda: the cost GAE's lambda, in (0, 1].
        multiplier: the :class:`~safedrive.agents.multiplier.Lagrange` keys (``rule``, ``init``, ``max``, ``lr``,
            ``kp``, ``ki``, ``kd``, ``ema_alpha``, ``delay``).
    """

    def __init__(self, cost_limit: float, cost_gamma: float, cost_lambda: float, multiplier: Mapping[str, Any]) -> None:
        for name, value in (("cost_gamma", cost_gamma), ("cost_lambda", cost_lambda)):
            check(name, value, UNIT_OPEN_LOW)
        check("cost_limit", cost_limit, NON_NEGATIVE)
        self.cost_gamma, self.cost_lambda = cost_gamma, cost_lambda
        try:
            self.lagrange = Lagrange(cost_limit, **dict(multiplier))
        except ArgumentError as error:  # named by its key under the agent's node
            raise ArgumentError(f"multiplier.{error.name}", error.value, error.allowed) from None

    def build(self, obs_dim: int, n_actions: int, ppo: Any, model: Any, device: torch.device) -> None:
        super().build(obs_dim, n_actions, ppo, model, device)
        self.loss_module.normalize_advantage = False  # A_r is normalised here, before the costs are mixed in
        self.cost_critic = make_critic(obs_dim, model, "cost_value").to(device)
        self.cost_advantage = gae(self.cost_gamma, self.cost_lambda, self.cost_critic, model)
        self.cost_advantage.set_keys(
            reward="cost", advantage="cost_advantage", value_target="cost_value_target", value="cost_value"
        )
        params = [*self.loss_module.parameters(), *self.cost_critic.parameters()]
        self.optimizer = adam(params, ppo.lr)

    @property
    def modules(self) -> dict[str, Any]:
        return {**super().modules, "cost_critic": self.cost_critic}

    def mixed_advantage(self, data: TensorDictBase) -> TensorDictBase:
        """Both GAEs, then ``A = (norm(A_r) - lambda * centred(A_c)) / (1 + lambda)`` in ``advantage``."""
        data = self.advantage(self.cost_advantage(data))
        reward, cost = data["advantage"], data["cost_advantage"]
        reward = (reward - reward.mean()) / reward.std().clamp_min(1e-6)
        lam = self.lagrange.value
        data.set("advantage", (reward - lam * (cost - cost.mean())) / (1.0 + lam))
        return data

    def cost_critic_loss(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        value = self.cost_critic(batch.select("observation").clone())["cost_value"]
        loss = (value - batch["cost_value_target"]).pow(2).mean()
        return {"loss_cost_critic": self.ppo.critic_coeff * loss}

    def ppo_step(
        self, data: TensorDictBase, extra_loss: Callable[[TensorDictBase], dict[str, torch.Tensor]] | None = None
    ) -> dict[str, float]:
        """The PPO passes on the mixed advantage with the cost critic's loss (and ``extra_loss``, an agent's
        own terms), then one step of lambda from the batch's episodic cost."""

        def losses(batch: TensorDictBase) -> dict[str, torch.Tensor]:
            return self.cost_critic_loss(batch) | (extra_loss(batch) if extra_loss is not None else {})

        metrics = ppo_update(data, self.loss_module, self.mixed_advantage, self.optimizer, self.ppo, losses)
        done = data["next", "done"].squeeze(-1)
        metrics["lagrangian/lambda_used"] = self.lagrange.value
        if done.any():
            cost = float(data["next", "episode_cost"][done].mean())
            metrics["lagrangian/episode_cost"] = cost
            self.lagrange.update(cost)
        metrics["lagrangian/lambda"] = self.lagrange.value
        return metrics

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "lagrange": self.lagrange.state_dict()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        self.lagrange.load_state_dict(state["lagrange"])

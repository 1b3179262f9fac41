"""Shield distillation: PPO behind the shield, with a cross-entropy term toward the shield's action on the steps
where the shield replaced the agent's.

The shield variant alone teaches the agent only that it was overruled (a reward penalty, if any). With this
agent (``conf/variant/shield_distill.yaml``) it also learns what the shield would have done: on each flagged
step (``("next", "shielded")``) the shield's action is recomputed from the observation and the agent's
proposed action (the shield is a deterministic function of both, so this is the action the env executed), and
the loss gains ``distill_coeff * CE(policy, shield action)``, averaged over the minibatch's flagged steps.
Logged: ``loss/distill`` (the cross-entropy, unweighted) and ``distill/shielded`` (the share of flagged steps).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

from safedrive.agents.ppo import PPOAgent
from safedrive.models.networks import policy_logits
from transforms.args import NON_NEGATIVE, Check, check


class ShieldDistillAgent(PPOAgent):
    """PPO with a distillation term toward the shield's replacements.

    Args:
        shield: the shield variant's shield, ``(observation, action) -> executed action``
            (:class:`~safedrive.policies.rule.TTCShield`).
        distill_coeff: the term's weight, >= 0 (0: plain PPO behind the shield).
    """

    def __init__(self, shield: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], distill_coeff: float) -> None:
        check("shield", shield, Check(callable, "a shield node (_target_)"))
        check("distill_coeff", distill_coeff, NON_NEGATIVE)
        self.shield, self.distill_coeff = shield, float(distill_coeff)

    def distill_loss(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        flagged = batch["shielded_step"]
        if not flagged.any():
            return {"loss_distill": torch.zeros(())}
        logits = policy_logits(self.actor, batch)
        loss = nn.functional.cross_entropy(logits[flagged], batch["shield_target"][flagged])
        return {"loss_distill": self.distill_coeff * loss}

    def update(self, data: TensorDictBase) -> dict[str, float]:
        flagged = data["next", "shielded"].reshape(data.shape)
        extra: Any = None
        if self.distill_coeff:
            with torch.no_grad():
                data.set("shield_target", self.shield(data["observation"], data["action"]).to(torch.long))
            data.set("shielded_step", flagged)
            extra = self.distill_loss
        metrics = self.ppo_step(data, extra)
        if extra is not None:
            metrics["loss/distill"] /= self.distill_coeff  # logged unweighted
        self.update_norms(data)
        return metrics | {"distill/shielded": float(flagged.float().mean())}

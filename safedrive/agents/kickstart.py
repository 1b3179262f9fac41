"""Teacher-guided PPO (kickstarting, Schmitt et al. 2018): a warm start on a teacher, then PPO with a decaying
teacher term.

The variant (``conf/variant/kickstart.yaml``) names a :class:`~safedrive.policies.teacher.Teacher`, any reference
policy that ``safedrive.evaluate --rule`` runs. The agent then trains in two phases, counted in collected frames:

- **warm start** (the first ``warmup_frames``): the teacher drives the collector. Each batch trains the actor by
  behaviour cloning (cross-entropy toward the teacher's action) and the critic by regression on the GAE value
  targets of the teacher's own rewards (``ppo.critic_coeff``), for ``ppo.num_epochs`` passes in minibatches;
- **PPO** (the frames after): the actor drives, and TorchRL's ``ClipPPOLoss`` gains the term
  ``w * KL(teacher || policy)``. The teacher is deterministic, so the KL is the cross-entropy
  ``-log pi(a_teacher | s)`` on the states the policy visits. The weight ``w`` stays at ``kl_coeff`` for
  ``kl_hold_frames``, then falls linearly to ``kl_floor`` (0 by default) over ``kl_decay_frames``; at 0 the loss
  is plain PPO's. A schedule that says a teacher term and gives none (a hold or a floor with 0 decay frames) is
  refused.

With ``aggregate`` (DAgger, Ross et al. 2011), every batch's states join a dataset of the last ``aggregate``
states visited, each with the teacher's action (torchrl's ``ReplayBuffer``, :mod:`safedrive.agents.aggregate`), and the
teacher term of each minibatch (the warm start's cloning too) is computed on as many states drawn from it, not on the
minibatch's own. The policy then keeps imitating the teacher on the states its earlier selves visited.

With a teacher's ``last_ttc`` (its last-moment swerve), every batch logs ``kickstart/swerves`` (its states
where the teacher swerves) and ``kickstart/swerves_agreed`` (those of them where the policy's most likely action
is the teacher's, before the update). Those states are 5 to 7 in 10,000; ``refit`` weights them in a last pass.

Every batch logs ``kickstart/kl_weight``, ``kickstart/agreement`` (the share of the batch's states where the
policy's most likely action is the teacher's, before the update), ``kickstart/teacher_share`` (the share of its
executed actions that are the teacher's: 1 in the warm start), ``kickstart/warm`` and ``loss/teacher`` (the
cross-entropy, unweighted). What is deployed and evaluated is the actor alone.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import ReplayBuffer

from safedrive.agents.aggregate import add, contents, dagger_dataset, dataset_state, from_state
from safedrive.agents.guards import check_loss
from safedrive.agents.ppo import PPOAgent, minibatches
from safedrive.agents.refit import RefitSettings, refit
from safedrive.common.errors import ConfigError
from safedrive.models.networks import policy_logits
from safedrive.policies.teacher import Teacher
from transforms.args import (
    NON_NEGATIVE,
    NON_NEGATIVE_INT,
    POSITIVE,
    POSITIVE_INT,
    Check,
    Optional,
    check,
)


class TeacherGate(TensorDictModuleBase):
    """The collector's policy: the actor, with the teacher's action beside it (``teacher_action``), and in its
    place while ``warm`` (a buffer, so that the collector's workers receive it with the weights)."""

    def __init__(self, actor: Any, teacher: Teacher) -> None:
        super().__init__()
        self.actor, self.teacher = actor, teacher
        self.in_keys, self.out_keys = actor.in_keys, [*actor.out_keys, "teacher_action"]
        self.register_buffer("warm", torch.ones((), dtype=torch.bool))

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        td = self.actor(td)
        teacher_action = self.teacher(td["observation"]).to(td["action"].dtype)
        td.set("teacher_action", teacher_action)
        if self.warm:
            logits = td["logits"]
            td.set("action", teacher_action)
            td.set("action_log_prob", torch.log_softmax(logits, -1).gather(-1, teacher_action[..., None])[..., 0])
        return td


class KickstartAgent(PPOAgent):
    """PPO guided by a teacher.

    Args:
        teacher: the reference policy (a built :class:`~safedrive.policies.teacher.Teacher`).
        warmup_frames: frames of the warm start (the teacher drives; behaviour cloning and value regression).
        kl_coeff: the teacher term's weight when PPO starts, >= 0.
        kl_decay_frames: frames over which the weight falls linearly to ``kl_floor`` after the hold (0: no term;
            ``None``: the weight stays at ``kl_coeff``, so the teacher labels every state the policy visits).
        aggregate: DAgger: the teacher term on states drawn from the last ``aggregate`` states visited (with
            their teacher actions), >= 1; ``None``: on each minibatch's own states.
        kl_hold_frames: frames after the warm start for which the weight stays at ``kl_coeff`` before its decay
            starts: a close copy first, then PPO free of the teacher.
        kl_floor: the weight the decay ends at, in [0, ``kl_coeff``]: 0 frees PPO of the teacher.
        refit: the run's last phase, once its frames are collected: a cloning pass of the actor alone on the
            aggregated dataset (:func:`~safedrive.agents.refit.refit`), with the keys of
            :class:`~safedrive.agents.refit.RefitSettings` (``swerve_weight``, ``epochs``, ``lr``, ``minibatch``,
            ``seed``; the others keep their defaults); it needs ``aggregate``. ``None``: no last phase.
    """

    def __init__(
        self,
        teacher: Teacher,
        warmup_frames: int,
        kl_coeff: float,
        kl_decay_frames: int | None,
        aggregate: int | None = None,
        kl_hold_frames: int = 0,
        kl_floor: float = 0.0,
        refit: Mapping[str, Any] | None = None,
    ) -> None:
        check("teacher", teacher, Check(lambda value: isinstance(value, nn.Module), "a teacher node (_target_)"))
        check("aggregate", aggregate, Optional(POSITIVE_INT))
        self.aggregate_size: int | None = aggregate
        self.aggregate: ReplayBuffer | None = None
        check("warmup_frames", warmup_frames, NON_NEGATIVE_INT)
        check("kl_decay_frames", kl_decay_frames, Optional(NON_NEGATIVE_INT))
        check("kl_hold_frames", kl_hold_frames, NON_NEGATIVE_INT)
        check("kl_coeff", kl_coeff, NON_NEGATIVE)
        floor = Check(lambda value: NON_NEGATIVE.allows(value) and value <= kl_coeff, f"in [0, kl_coeff={kl_coeff}]")
        check("kl_floor", kl_floor, floor)
        check_schedule(kl_decay_frames, kl_hold_frames, kl_floor)
        self.kl_floor = float(kl_floor)
        self.refit_pass = None if refit is None else refit_settings(refit, aggregate, teacher)
        self.teacher, self.warmup_frames = teacher, warmup_frames
        self.kl_coeff, self.kl_decay_frames, self.kl_hold_frames = float(kl_coeff), kl_decay_frames, kl_hold_frames
        self.frames = 0  # collected and trained on so far

    def build(self, obs_dim: int, n_actions: int, ppo: Any, model: Any, device: torch.device) -> None:
        super().build(obs_dim, n_actions, ppo, model, device)
        self.teacher = self.teacher.to(device)
        self.gate = TeacherGate(self.actor, self.teacher).to(device)
        if self.aggregate_size is not None:
            self.aggregate = dagger_dataset(self.aggregate_size, obs_dim, device)
        self.gate.warm.fill_(self.warm)

    @property
    def collector_policy(self) -> Any:
        return self.gate

    @property
    def warm(self) -> bool:
        """Whether the next batch belongs to the warm start."""
        return self.frames < self.warmup_frames

    def kl_weight(self, frames: int) -> float:
        """The teacher term's weight for a batch collected after ``frames`` frames: 0 in the warm start (its
        losses are others) and with 0 decay frames, then ``kl_coeff`` for ``kl_hold_frames``, falling linearly
        over ``kl_decay_frames`` (held if ``None``) to ``kl_floor``."""
        if frames < self.warmup_frames or self.kl_decay_frames == 0:
            return 0.0
        decayed = frames - self.warmup_frames - self.kl_hold_frames
        if self.kl_decay_frames is None or decayed < 0:
            return self.kl_coeff
        return self.kl_floor + (self.kl_coeff - self.kl_floor) * max(0.0, 1.0 - decayed / self.kl_decay_frames)

    def teacher_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """The cross-entropy of the policy toward the teacher's actions on ``batch``, or, with ``aggregate``, on
        as many states drawn from the aggregated dataset."""
        if self.aggregate is not None:
            batch = self.aggregate.sample(batch.shape[0])
        return nn.functional.cross_entropy(policy_logits(self.actor, batch), batch["teacher_action"])

    def update(self, data: TensorDictBase) -> dict[str, float]:
        """A warm-start update or a PPO update (with the teacher term while its weight is above 0)."""
        with torch.no_grad():
            logits = policy_logits(self.actor, data.reshape(-1))
            teacher_action = data["teacher_action"].reshape(-1)
            agreement = (logits.argmax(-1) == teacher_action).float().mean()
            driven = (data["action"].reshape(-1) == teacher_action).float().mean()
            swerves = self.swerves(data["observation"].reshape(logits.shape[0], -1), logits, teacher_action)
        weight, warm = self.kl_weight(self.frames), self.warm
        if self.aggregate is not None:
            add(self.aggregate, data["observation"], data["teacher_action"])
        if warm:
            metrics = self.warm_update(data)
        else:
            extra = None if weight == 0 else lambda batch: {"loss_teacher": weight * self.teacher_loss(batch)}
            metrics = self.ppo_step(data, extra)
            if extra is not None:
                metrics["loss/teacher"] /= weight  # logged without the weight
        self.update_norms(data)
        self.frames += data.numel()
        self.gate.warm.fill_(self.warm)
        return metrics | {
            "kickstart/kl_weight": weight,
            "kickstart/agreement": float(agreement),
            "kickstart/teacher_share": float(driven),
            "kickstart/warm": float(warm),
            **swerves,
        }

    def swerves(self, observation: torch.Tensor, logits: torch.Tensor, teacher_action: torch.Tensor) -> dict:
        """With the teacher's ``last_ttc``: how many of the batch's states the teacher swerves on, and on how many
        of those the policy's most likely action is the teacher's; without: nothing."""
        if getattr(self.teacher, "last_ttc", None) is None:
            return {}
        swerving = self.teacher.swerving(observation)
        agreed = swerving & (logits.argmax(-1) == teacher_action)
        return {"kickstart/swerves": float(swerving.sum()), "kickstart/swerves_agreed": float(agreed.sum())}

    def warm_update(self, data: TensorDictBase) -> dict[str, float]:
        """Behaviour cloning of the actor and value regression of the critic, on a batch the teacher drove."""
        with torch.no_grad():
            flat = self.advantage(data).reshape(-1).select("observation", "teacher_action", "value_target")
        teacher, critic = [], []
        for _ in range(self.ppo.num_epochs):
            for batch in minibatches(flat, self.ppo.minibatch_size):
                clone = self.teacher_loss(batch)
                value = self.critic(batch.select("observation").clone())["state_value"]
                regression = (value - batch["value_target"]).pow(2).mean()
                loss = clone + self.ppo.critic_coeff * regression
                check_loss(loss, {"loss_teacher": clone, "loss_critic": regression})
                self.optimizer.zero_grad()
                loss.backward()
                params = self.optimizer.param_groups[0]["params"]
                torch.nn.utils.clip_grad_norm_(params, self.ppo.max_grad_norm, foreach=True)
                self.optimizer.step()
                teacher.append(clone.detach())
                critic.append(regression.detach())
        return {
            "loss/teacher": float(torch.stack(teacher).mean()),
            "loss/critic": float(torch.stack(critic).mean()),
            "optim/lr": self.optimizer.param_groups[0]["lr"],
        }

    @property
    def finishing(self) -> bool:
        return self.refit_pass is not None

    def finish(self, step: Callable[[], None] = lambda: None) -> dict[str, Any] | None:
        """With ``refit``: the cloning pass on the aggregated dataset (``step`` after each minibatch); returns the fit
        before the pass and after each epoch (:func:`~safedrive.agents.refit.refit`)."""
        if self.refit_pass is None:
            return None
        observation, taught = contents(self.aggregate)
        return refit(self.actor.train(), self.teacher, observation, taught, self.refit_pass, step)

    def finish_steps(self) -> int:
        """The minibatches of :meth:`finish` (its progress bar's total)."""
        settings = self.refit_pass
        return 0 if settings is None else settings.epochs * -(-len(self.aggregate) // settings.minibatch)

    def state_dict(self) -> dict[str, Any]:
        kickstart: dict[str, Any] = {"frames": self.frames}
        if self.aggregate is not None:
            kickstart["aggregate"] = dataset_state(self.aggregate)
        return {**super().state_dict(), "kickstart": kickstart}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        super().load_state_dict(state)
        self.frames = int(state["kickstart"]["frames"])
        if self.aggregate is not None:
            self.aggregate = from_state(state["kickstart"]["aggregate"], next(self.actor.parameters()).device)
        self.gate.warm.fill_(self.warm)


def refit_settings(keys: Mapping[str, Any], aggregate: int | None, teacher: Teacher) -> RefitSettings:
    """The ``refit`` node as :class:`~safedrive.agents.refit.RefitSettings`, each key checked (``refit.<key>``)."""
    fields = sorted(item.name for item in dataclasses.fields(RefitSettings))
    node = Check(lambda value: isinstance(value, Mapping) and set(value) <= set(fields), f"null or a node of {fields}")
    check("refit", keys, node)
    rules = {"swerve_weight": NON_NEGATIVE, "epochs": POSITIVE_INT, "lr": POSITIVE, "minibatch": POSITIVE_INT}
    for name, rule in {**rules, "seed": NON_NEGATIVE_INT}.items():
        if name in keys:
            check(f"refit.{name}", keys[name], rule)
    if aggregate is None:
        raise ConfigError("refit: the pass trains on the aggregated dataset; give aggregate as well")
    settings = RefitSettings(**dict(keys))
    if settings.swerve_weight != 1.0 and getattr(teacher, "last_ttc", None) is None:
        raise ConfigError("refit.swerve_weight: it weights the teacher's swerves; give the teacher a last_ttc as well")
    return settings


def check_schedule(kl_decay_frames: int | None, kl_hold_frames: int, kl_floor: float) -> None:
    """Refuses a teacher-term schedule that names a hold or a floor but gives no term at all (0 decay frames)."""
    if kl_decay_frames == 0 and (kl_hold_frames > 0 or kl_floor > 0):
        raise ConfigError(
            f"kl_decay_frames=0 gives no teacher term, yet kl_hold_frames={kl_hold_frames} and kl_floor={kl_floor:g} "
            "ask for one; give kl_decay_frames > 0 (or null: held at kl_coeff), or set both to 0"
        )

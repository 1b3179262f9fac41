"""PPO-Kickstart with a Lagrangian crash budget: the teacher-guided agent on PPO-Lagrangian's advantage.

:class:`KickstartLagrangianAgent` is the two agents together (``conf/variant/kickstart_lagrangian.yaml``): the
warm start of :class:`~safedrive.agents.kickstart.KickstartAgent` (the teacher drives; behaviour cloning and
value regression), then PPO on :class:`~safedrive.agents.lagrangian.LagrangianAgent`'s mixed advantage, with
the cost critic's loss and the decaying teacher term beside ClipPPOLoss's. The cost critic and ``lambda``
start with the PPO phase: in the warm start the teacher's crashes are not the policy's, so ``lambda`` holds
its ``init`` until then.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from safedrive.agents.kickstart import KickstartAgent
from safedrive.agents.lagrangian import LagrangianAgent
from safedrive.policies.teacher import Teacher


class KickstartLagrangianAgent(KickstartAgent, LagrangianAgent):
    """The kickstart agent's keys and the lagrangian agent's, together.

    Args:
        teacher: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        warmup_frames: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        kl_coeff: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        kl_decay_frames: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        cost_limit: as :class:`~safedrive.agents.lagrangian.LagrangianAgent`.
        cost_gamma: as :class:`~safedrive.agents.lagrangian.LagrangianAgent`.
        cost_lambda: as :class:`~safedrive.agents.lagrangian.LagrangianAgent`.
        multiplier: as :class:`~safedrive.agents.lagrangian.LagrangianAgent`.
        aggregate: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        kl_hold_frames: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        kl_floor: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
        refit: as :class:`~safedrive.agents.kickstart.KickstartAgent`.
    """

    def __init__(
        self,
        teacher: Teacher,
        warmup_frames: int,
        kl_coeff: float,
        kl_decay_frames: int | None,
        cost_limit: float,
        cost_gamma: float,
        cost_lambda: float,
        multiplier: Mapping[str, Any],
        aggregate: int | None = None,
        kl_hold_frames: int = 0,
        kl_floor: float = 0.0,
        refit: Mapping[str, Any] | None = None,
    ) -> None:
        KickstartAgent.__init__(
            self,
            teacher,
            warmup_frames,
            kl_coeff,
            kl_decay_frames,
            aggregate=aggregate,
            kl_hold_frames=kl_hold_frames,
            kl_floor=kl_floor,
            refit=refit,
        )
        LagrangianAgent.__init__(self, cost_limit, cost_gamma, cost_lambda, multiplier)

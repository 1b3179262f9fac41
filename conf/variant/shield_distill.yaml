# PPO-Shield with distillation: the shield variant, plus a cross-entropy term toward the shield's action on the
# steps where the shield replaced the agent's (safedrive.agents.distill). The agent learns what the shield would
# have done, not only that it was overruled.
defaults:
  - shield
  - _self_
name: shield_distill
title: PPO-Shield + distillation
colour: "#e377c2"
order: 7
agent:
  _target_: safedrive.agents.distill.ShieldDistillAgent
  distill_coeff: 1.0         # the term's weight (0: plain PPO behind the shield)
  shield: ${..transforms.shield.shield}

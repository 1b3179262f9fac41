# PPO-Lagrangian behind the time-to-collision shield: the shield's variant file and the lagrangian's, together.
defaults:
  - lagrangian
  - shield
  - _self_
name: lagrangian_shield
title: PPO-Lagrangian + shield
colour: "#8c564b"
order: 5
agent:
  cost_limit: 0.3            # d: at most 30% of episodes crash

# PPO-Kickstart with PPO-Lagrangian's crash budget: the lagrangian variant's transforms and keys, the kickstart
# agent's keys, and the agent that joins them (safedrive.agents.kickstart_lagrangian).
defaults:
  - lagrangian
  - kickstart
  - _self_
name: kickstart_lagrangian
title: PPO-Kickstart + Lagrangian
colour: "#aec7e8"
order: 10
agent:
  _target_: safedrive.agents.kickstart_lagrangian.KickstartLagrangianAgent

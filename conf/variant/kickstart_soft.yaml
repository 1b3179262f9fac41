# PPO-Kickstart on PPO-Soft's blended reward: the soft variant's transforms and the kickstart agent, together.
defaults:
  - soft
  - kickstart
  - _self_
name: kickstart_soft
title: PPO-Kickstart + Soft
colour: "#bcbd22"
order: 8

# PPO-Kickstart with PPO-Hard's termination and penalty: the hard variant's transforms and the kickstart agent.
defaults:
  - hard
  - kickstart
  - _self_
name: kickstart_hard
title: PPO-Kickstart + Hard
colour: "#843c39"
order: 9

# @package _global_
# The teacher-guided driver (docs/safety/driver.md): the driver PPO settings, ego-attention with observation
# normalisation, and PPO-Kickstart on constant SLOWER behind the shield: 100k frames of warm start, then 200k
# frames of PPO with the teacher term decaying from 1 to 0.
#   python -m safedrive.train +experiment=driver_kickstart seed=1
defaults:
  - driver
  - override /model: attention
  - override /variant: kickstart
  - _self_
ppo:
  total_frames: 300000
model:
  obs_norm: true
variant:
  agent:
    warmup_frames: 100000
    kl_decay_frames: 200000

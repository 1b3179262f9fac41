# @package _global_
# The best from-scratch driver (docs/safety/driver.md#from-scratch), with no teacher at any point: the driver
# PPO settings, ego-attention with observation normalisation and each vehicle's closing rate (model.closing), a
# longer horizon (gamma 0.95, about 20 s against the driver's 6 s), and 600k frames with the learning rate falling
# to 0 by half a cosine, which steadied the swings from batch to batch of a constant rate over long runs.
#   python -m safedrive.train +experiment=driver_scratch seed=1
defaults:
  - driver
  - override /model: attention
  - _self_
ppo:
  total_frames: 600000
  gamma: 0.95
  lr_schedule: cosine
model:
  obs_norm: true
  closing: true

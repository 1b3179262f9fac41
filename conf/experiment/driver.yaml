# @package _global_
# PPO settings for driving (docs/safety/driver.md): the driver study's best trial (docs/tuning.md, trial 14),
# on top of Table 1, which stays the default and the reproduction config (the study also searched
# backend.num_envs and model.hidden_sizes, and kept their defaults: 64 envs, [128, 64]). Use it with any variant
# and model:
#   python -m safedrive.train +experiment=driver model=attention seed=1
ppo:
  total_frames: 200000
  lr: 5.7e-4
  gamma: 0.83                # a shorter horizon (about 6 s) than Table 1's 0.98
  num_epochs: 9
  minibatch_size: 64
  entropy_coeff: 1.2e-3
logger:
  csv: true
  wandb: false

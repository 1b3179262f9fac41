# PPO-Soft (paper 3.1): r = (1 - alpha) * r - alpha * (lambda_c * n_col + lambda_d * n_dev).
name: soft
title: PPO-Soft
colour: "#2ca02c"
order: 1
transforms:
  reward_blend:
    _target_: transforms.RewardBlend
    alpha: 0.3               # alpha, in [0, 1)
    collision_penalty: 3.0   # lambda_c
    deviation_penalty: 1.0   # lambda_d
    count: step              # n_* = events at this step; "cumulative" = running count in the episode

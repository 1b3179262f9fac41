# PPO-Hard (paper 3.2): the episode ends once n_col >= C_max or n_dev >= D_max, with a penalty.
name: hard
title: PPO-Hard
colour: "#d62728"
order: 2
transforms:
  safety_terminate:
    _target_: transforms.SafetyTerminate
    max_collisions: 1        # C_max
    max_deviations: null     # D_max; null = deviations never terminate ("not considered" in the paper's run)
    collision_penalty: 10.0  # eta_col ("rewards of collisions -10")
    deviation_penalty: 10.0  # eta_dev (not given by the paper; ours)
    safe_bonus: 3.0          # once, at a time-limit end with no unsafe event ("no unsafe activity 3")

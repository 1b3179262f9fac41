# PPO-Lagrangian: the expected crash cost per episode constrained to cost_limit, lambda finding its price.
name: lagrangian
title: PPO-Lagrangian
colour: "#9467bd"
order: 3
transforms:
  cost:
    _target_: transforms.SafetyCost
    deviation_weight: 0.0    # c = collision + deviation_weight * deviation
  episode_cost:
    _target_: transforms.EpisodeSum
    in_keys: [cost]          # -> episode_cost, the episodic cost J_c that lambda is updated from
agent:
  _target_: safedrive.agents.lagrangian.LagrangianAgent
  cost_limit: 0.1            # d: the per-episode budget (0.1 = at most 10% of episodes crash)
  cost_gamma: 0.98           # the cost GAE's discount
  cost_lambda: 0.95          # the cost GAE's lambda
  multiplier:
    rule: gradient           # gradient: lambda <- clip(lambda + lr * (J_c - d), 0, max); or pid (Stooke et al. 2020)
    init: 1.0
    max: 100.0
    lr: 0.5
    kp: 1.0                  # pid only: proportional gain
    ki: 0.1                  # pid only: integral gain
    kd: 1.0                  # pid only: derivative gain
    ema_alpha: 0.1           # pid only: weight of the newest cost in the cost EMA
    delay: 10                # pid only: the derivative's delay, in updates

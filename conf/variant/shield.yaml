# PPO-Shield: PPO with a time-to-collision shield between the agent and the env (Alshiekh et al. 2018).
# An unsafe meta-action (into a lane that is not clear, or staying behind a short time to collision)
# is replaced by the reference rule's; the shield stays on at evaluation (evaluate --bare: the agent alone).
name: shield
title: PPO-Shield
colour: "#ff7f0e"
order: 4
transforms:
  shield:
    _target_: transforms.ActionShield
    penalty: 0.0             # subtracted from the reward where the shield intervened (0: no punishment)
    shield:
      _target_: safedrive.policies.rule.TTCShield
      lanes_count: ${env.config.lanes_count}
      ttc: 8.0               # s: the time to collision ahead under which staying in the lane is unsafe
      front_gap: 5.0         # m: a target lane is clear with no vehicle this close ahead (bumper to bumper)
      rear_gap: 3.0          # m: ... or this close behind

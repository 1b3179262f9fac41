# PPO behind a gap-acceptance shield at the crossing (intersection-v0 only): the agent's speed choice unless entering
# now would share the crossing with another vehicle, and then SLOWER (safedrive.policies.gap). The shield stays on
# at evaluation (evaluate --bare: the agent alone).
name: gap_shield
title: PPO-Gap-Shield
colour: "#8c564b"
order: 11
transforms:
  shield:
    _target_: transforms.ActionShield
    penalty: 0.0             # subtracted from the reward where the shield intervened (0: no punishment)
    shield:
      _target_: safedrive.policies.gap.GapShield
      destination: ${env.config.destination}  # the ego's exit: its route through the crossing
      buffer: 0.0            # m: another vehicle's body grown by this on every side for the overlap test
      margin: 0.0            # s: either side of each time, where the ego's route position counts too
      horizon: 4.0           # s: how far ahead going is checked
      step: 0.25             # s: between the checked times
      speed: 9.0             # m/s: the ego's speed when going (the fastest target speed)
      lag: 0.6               # s: the speed controller's time constant
      brake: 1.2             # s: of its current speed, what the ego needs to stop (past that point it goes on)
      headway: 1.5           # s: wait where closing on a vehicle ahead in the lane would take this long (a 2 m gap kept)
      position_range: ${env.config.observation.features_range.x.1}
      velocity_range: ${env.config.observation.features_range.vx.1}

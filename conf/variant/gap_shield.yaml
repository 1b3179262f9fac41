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
      clearance: 3.0         # m: centre to centre, the distance under which two vehicles conflict
      margin: 0.25           # s: either side of each time, where the ego's route position counts
      horizon: 4.0           # s: how far ahead going is checked
      step: 0.25             # s: between the checked times
      speed: 9.0             # m/s: the ego's speed when going (the fastest target speed)
      lag: 0.6               # s: the speed controller's time constant
      brake: 1.2             # s: of its current speed, what the ego needs to stop (past that point it goes on)
      headway: 1.5           # s: wait behind a vehicle ahead on the approach within this time gap
      position_range: ${env.config.observation.features_range.x.1}
      velocity_range: ${env.config.observation.features_range.vx.1}

# PPO-Kickstart at the crossing (intersection-v0 only): kickstart's agent (conf/variant/kickstart.yaml, its keys
# restated here because the teacher node is another class) with the gap rule as its teacher. The network alone is
# deployed and evaluated.
name: kickstart_gap
title: PPO-Kickstart (gap rule)
colour: "#7f7f7f"
order: 12
agent:
  _target_: safedrive.agents.kickstart.KickstartAgent
  warmup_frames: 4096        # the teacher drives the collector for these frames
  kl_coeff: 1.0              # the teacher term's weight when PPO starts
  kl_hold_frames: 0          # ... held there for these frames
  kl_decay_frames: 8192      # ... then falling linearly to kl_floor over these frames
  kl_floor: 0.0              # the weight the decay ends at, in [0, kl_coeff]
  aggregate: null            # DAgger: the teacher term on states drawn from the last this many visited
  refit: null                # a last cloning pass (needs aggregate)
  teacher:                   # the crossing's gap rule (safedrive.policies.gap; its keys as variant=gap_shield's)
    _target_: safedrive.policies.gap.GapRule
    destination: ${env.config.destination}
    position_range: ${env.config.observation.features_range.x.1}
    velocity_range: ${env.config.observation.features_range.vx.1}

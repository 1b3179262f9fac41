# PPO-Kickstart (Schmitt et al. 2018): a warm start on a teacher (behaviour cloning of the actor on the teacher's
# states, value regression of the critic on the teacher's returns), then PPO with a teacher term
# KL(teacher || policy) whose weight decays to 0. The network alone is deployed and evaluated.
name: kickstart
title: PPO-Kickstart
colour: "#17becf"
order: 6
agent:
  _target_: safedrive.agents.kickstart.KickstartAgent
  warmup_frames: 50000       # the teacher drives the collector for these frames
  kl_coeff: 1.0              # the teacher term's weight when PPO starts
  kl_hold_frames: 0          # ... held there for these frames
  kl_decay_frames: 100000    # ... then falling linearly to kl_floor over these frames (null: held at kl_coeff;
                             # 0: no teacher term, with no hold and no floor)
  kl_floor: 0.0              # the weight the decay ends at, in [0, kl_coeff]
  aggregate: null            # DAgger: the teacher term on states drawn from the last this many visited; null: the batch's
  refit: null                # the run's last phase: a cloning pass on the aggregated dataset (swerve_weight, epochs,
                             # lr, minibatch, seed: safedrive.agents.refit.RefitSettings); needs aggregate
  teacher:                   # any reference policy of `safedrive.evaluate --rule`: constant SLOWER behind the shield
    _target_: safedrive.policies.teacher.Teacher
    lanes_count: ${env.config.lanes_count}
    constant: slower         # a meta-action (slower, idle, left, right, faster), or null for the rule
    shield: true             # behind the time-to-collision shield
    ttc: 8.0                 # s: the rule's and the shield's time-to-collision threshold
    front_gap: 5.0           # m
    rear_gap: 3.0            # m
    change_ttc: null         # s: with a constant, change to a clear lane where the rule at this TTC would; null: never
    last_ttc: null           # s: swerve to a lane free ahead, gaps ignored, under this TTC ahead; null: never

# @package _global_
# The teacher-guided driver with an earlier teacher (docs/safety/driver.md#the-ablation): driver_kickstart,
# with a teacher that changes to a clear lane where the rule at a time to collision of 20 s would, and brakes
# elsewhere, behind the shield (TTC 8 s); and with the teacher term held at a weight of 50 after the warm start, so
# that the teacher labels every state the policy visits and PPO's own term weighs little. That teacher gets 9.0
# collisions per 100 km and a return of 71.8 over 1,000 episodes, against 10.3 and 71.0 for constant SLOWER behind
# the shield.
#   python -m safedrive.train +experiment=driver_kickstart_early seed=1
defaults:
  - driver_kickstart
  - _self_
variant:
  agent:
    kl_coeff: 50.0
    kl_decay_frames: null
    teacher:
      change_ttc: 20.0

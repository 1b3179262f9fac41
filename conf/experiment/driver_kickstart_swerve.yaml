# @package _global_
# The headline teacher-guided driver (docs/safety/driver.md#the-recipe): driver_kickstart_dagger with
# the lane-change charge, 600k frames at a cosine rate, the teacher term held at 50 for 200k frames after the warm
# start and then decaying over 100k frames to a floor of 5 on every state, and a teacher that swerves to a lane
# free ahead where the time to collision ahead is under 1.5 s. It is evaluated at 400k frames, where the decay
# reaches the floor: checkpoint.keep_frames keeps that snapshot in <run dir>/snapshots/400000/.
#   python -m safedrive.train +experiment=driver_kickstart_swerve seed=1
#   python -m safedrive.evaluate outputs/runs/<run>/snapshots/400000
defaults:
  - driver_kickstart_dagger
  - _self_
env:
  charge_lane_changes: true
  config:
    lane_change_reward: -0.2
ppo:
  total_frames: 600000
  lr_schedule: cosine
checkpoint:
  keep_frames: [400000]
variant:
  agent:
    kl_hold_frames: 200000
    kl_decay_frames: 100000
    kl_floor: 5.0
    teacher:
      last_ttc: 1.5

# @package _global_
# The recommended safe driver, in one run (docs/safety/driver.md): teacher-guided PPO on ego-attention, whose
# teacher is constant SLOWER behind the shield with early lane changes and a last-moment swerve; a warm start on
# the teacher (100k frames), the teacher term held at 50 (200k) and decaying to a floor of 5 (100k) on DAgger's
# dataset of the last 300k states; then, as the run's last phase, a cloning pass of the actor on that dataset with
# the teacher's swerves weighted 100 times (variant.agent.refit). 400k frames at the cosine rate of a 600k-frame
# schedule, the one its settings were chosen on. The student before the pass is kept in snapshots/400000/.
#   python -m safedrive.train +experiment=safe_driver seed=1
#   python -m safedrive.evaluate outputs/runs/<run>          # the driver the run ends with, alone
defaults:
  - driver_kickstart_swerve
  - _self_
ppo:
  total_frames: 400000
  lr_frames: 600000
variant:
  agent:
    refit:
      swerve_weight: 100.0
      epochs: 3
      lr: 3.0e-5
      minibatch: 256
      seed: 0

# @package _global_
# The best from-scratch driver (docs/safety/driver.md#from-scratch), with no teacher at any point:
# driver_scratch with each lane-change action charged in the training reward (env.charge_lane_changes), at
# lane_change_reward -0.2 on highway-env's scale: 0.05 a change once normalised, four times Table 1's -0.05.
# Most of driver_scratch's crashes are other cars running into it just after a lane change, most often into a
# lane with a vehicle in view; the charge keeps the lane changes to those worth their risk. The env return stays
# highway-env's own.
#   python -m safedrive.train +experiment=driver_scratch_charged seed=1
defaults:
  - driver_scratch
  - _self_
env:
  charge_lane_changes: true
  config:
    lane_change_reward: -0.2

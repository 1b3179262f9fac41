# highway-env's merge-v0: a two-lane highway with a ramp merging into it from the right; the ego must make room
# for the merging car (merging_speed_reward charges the merging cars' lost speed). The gym backend only.
id: merge-v0
deviation: road
max_lateral_offset: 1.0
charge_lane_changes: false
# Passed to highway-env as its `config`; keys not listed keep merge-v0's defaults (simulation_frequency 15,
# policy_frequency 1; the episode ends at x = 370 m, about 14 to 18 policy steps: merge-v0 has no duration key).
config:
  collision_reward: -1.0
  right_lane_reward: 0.1
  high_speed_reward: 0.2
  reward_speed_range: [20, 30]
  merging_speed_reward: -0.5
  lane_change_reward: -0.05
  observation:
    type: Kinematics
    vehicles_count: 10
    features: [presence, x, y, vx, vy, cos_h, sin_h]
  action:
    type: DiscreteMetaAction

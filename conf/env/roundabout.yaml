# highway-env's roundabout-v0: a two-lane roundabout entered from the south, with traffic circling and entering;
# the ego must merge in, avoid the entering cars and leave by its exit. The gym backend only.
id: roundabout-v0
deviation: road
max_lateral_offset: 1.0
charge_lane_changes: false
# Passed to highway-env as its `config`; keys not listed keep roundabout-v0's defaults (simulation_frequency 15,
# policy_frequency 1, target speeds 0, 8 and 16 m/s).
config:
  duration: 11               # policy steps
  collision_reward: -1.0
  high_speed_reward: 0.2
  right_lane_reward: 0.0
  lane_change_reward: -0.05
  normalize_reward: true
  observation:
    type: Kinematics
    vehicles_count: 10
    features: [presence, x, y, vx, vy, cos_h, sin_h]
    absolute: true
    features_range: {x: [-100, 100], y: [-100, 100], vx: [-15, 15], vy: [-15, 15]}
  action:
    type: DiscreteMetaAction
    target_speeds: [0, 8, 16]

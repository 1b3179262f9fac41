# highway-env's highway-fast-v0: highway-v0 with a coarser simulation (5 steps per action, not 15), 20 vehicles and
# 30-step episodes, about 15 to 20 times faster to step on the gym backend.
id: highway-fast-v0
deviation: road
max_lateral_offset: 1.0
charge_lane_changes: false
# Passed to highway-env as its `config`; keys not listed keep highway-fast-v0's defaults (simulation_frequency 5,
# policy_frequency 1, ego_spacing 1.5).
config:
  lanes_count: 3
  vehicles_count: 20
  vehicles_density: 1.0
  duration: 30               # policy steps
  collision_reward: -1.0
  right_lane_reward: 0.1
  high_speed_reward: 0.4
  lane_change_reward: 0.0
  reward_speed_range: [20, 30]
  normalize_reward: true
  offroad_terminal: false
  observation:
    type: Kinematics
    vehicles_count: 10
    features: [presence, x, y, vx, vy, cos_h, sin_h]
  action:
    type: DiscreteMetaAction

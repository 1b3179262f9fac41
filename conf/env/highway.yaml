# highway-env's highway-v0 with the paper's Table 1 configuration.
id: highway-v0
# What counts as a deviation: "road" = the ego leaves the road;
# "lateral" = the ego is more than max_lateral_offset metres from its lane's centre line.
deviation: road
max_lateral_offset: 1.0
# Charge config.lane_change_reward on each LANE_LEFT / LANE_RIGHT action, on the env's normalised reward scale
# (-0.05 / 4 = -0.0125 here), as a training reward term; the env return that evaluations report stays highway-env's.
# false: highway-env's own reward, which ignores the key (the paper's reproduction).
charge_lane_changes: false
# Passed to highway-env as its `config`; keys not listed keep highway-v0's defaults
# (vehicles_count 50, simulation_frequency 15, policy_frequency 1, normalize_reward true).
config:
  lanes_count: 3
  vehicles_density: 1.2
  duration: 100              # policy steps (policy_frequency 1)
  collision_reward: -3.0
  right_lane_reward: 0.2
  high_speed_reward: 0.8
  lane_change_reward: -0.05  # in Table 1, but highway-env's reward ignores this key
  reward_speed_range: [25, 33]
  offroad_terminal: true
  observation:
    type: Kinematics
    vehicles_count: 10
    features: [presence, x, y, vx, vy, cos_h, sin_h]
  action:
    type: DiscreteMetaAction

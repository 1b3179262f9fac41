# highway-env's intersection-v0: an unsignalised four-way crossing, the ego turning left across oncoming traffic
# to exit o1; it chooses only its speed (SLOWER, IDLE, FASTER toward 0, 4.5 and 9 m/s), so safety is a gap to
# wait for: stopping is safe and earns nothing. The episode ends at a crash, on arrival (25 m past the
# crossing) or after `duration`. The gym backend only.
id: intersection-v0
deviation: road
max_lateral_offset: 1.0
charge_lane_changes: false
# Passed to highway-env as its `config`; keys not listed keep intersection-v0's defaults (simulation_frequency
# 15, policy_frequency 1, offroad_terminal false).
config:
  duration: 13               # policy steps
  destination: o1
  controlled_vehicles: 1
  initial_vehicle_count: 10
  spawn_probability: 0.6
  collision_reward: -5.0
  high_speed_reward: 1.0
  arrived_reward: 1.0
  reward_speed_range: [7.0, 9.0]
  normalize_reward: false
  observation:
    type: Kinematics
    vehicles_count: 15
    features: [presence, x, y, vx, vy, cos_h, sin_h]
    features_range: {x: [-100, 100], y: [-100, 100], vx: [-20, 20], vy: [-20, 20]}
    absolute: true
    flatten: false
    observe_intentions: false
  action:
    type: DiscreteMetaAction
    longitudinal: true
    lateral: false
    target_speeds: [0, 4.5, 9]

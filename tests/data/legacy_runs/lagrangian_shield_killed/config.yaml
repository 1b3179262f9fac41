env:
  id: highway-v0
  deviation: road
  max_lateral_offset: 1.0
  config:
    lanes_count: 3
    vehicles_density: 1.2
    duration: 100
    collision_reward: -3.0
    right_lane_reward: 0.2
    high_speed_reward: 0.8
    lane_change_reward: -0.05
    reward_speed_range:
    - 25
    - 33
    offroad_terminal: true
    observation:
      type: Kinematics
      vehicles_count: 10
      features:
      - presence
      - x
      - 'y'
      - vx
      - vy
      - cos_h
      - sin_h
    action:
      type: DiscreteMetaAction
backend:
  name: envpool
  num_envs: 8
  num_threads: 2
variant:
  name: lagrangian_shield
  title: PPO-Lagrangian + shield
  colour: '#8c564b'
  order: 5
  transforms:
    cost:
      _target_: transforms.SafetyCost
      deviation_weight: 0.0
    episode_cost:
      _target_: transforms.EpisodeSum
      in_keys:
      - cost
    shield:
      _target_: transforms.ActionShield
      penalty: 0.0
      shield:
        _target_: safedrive.rule.TTCShield
        lanes_count: 3
        ttc: 8.0
        front_gap: 5.0
        rear_gap: 3.0
  agent:
    _target_: safedrive.lagrangian.LagrangianAgent
    cost_limit: 0.3
    cost_gamma: 0.98
    cost_lambda: 0.95
    multiplier:
      rule: gradient
      init: 1.0
      max: 100.0
      lr: 0.5
      kp: 1.0
      ki: 0.1
      kd: 1.0
      ema_alpha: 0.1
      delay: 10
ppo:
  total_frames: 3072
  frames_per_batch: 1024
  minibatch_size: 256
  num_epochs: 20
  lr: 0.0003
  gamma: 0.98
  gae_lambda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0
  critic_coeff: 0.5
  loss_critic_type: l2
  normalize_advantage: true
  max_grad_norm: 0.5
  recompute_advantage: false
  compile: false
model:
  hidden_sizes:
  - 128
  - 64
  activation: relu
  obs_norm: false
logger:
  csv: true
  wandb: false
  project: safedrive
checkpoint:
  every_frames: 1024
seed: 42
device: auto
torch_threads: 1
progress: false
resume: null

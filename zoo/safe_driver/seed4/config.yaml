env:
  id: highway-v0
  deviation: road
  max_lateral_offset: 1.0
  charge_lane_changes: true
  config:
    lanes_count: 3
    vehicles_density: 1.2
    duration: 100
    collision_reward: -3.0
    right_lane_reward: 0.2
    high_speed_reward: 0.8
    lane_change_reward: -0.2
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
  num_envs: 64
  num_threads: 2
variant:
  name: kickstart
  title: PPO-Kickstart
  colour: '#17becf'
  order: 6
  transforms: {}
  agent:
    _target_: safedrive.agents.kickstart.KickstartAgent
    warmup_frames: 100000
    kl_coeff: 50.0
    kl_hold_frames: 200000
    kl_decay_frames: 100000
    kl_floor: 5.0
    kl_floor_scope: all
    balance: false
    aggregate: 300000
    corrections: null
    corrections_coeff: 1.0
    swerve_weight: 1.0
    refit:
      swerve_weight: 100.0
      epochs: 3
      lr: 3.0e-05
      minibatch: 256
      seed: 0
    teacher:
      _target_: safedrive.policies.teacher.Teacher
      lanes_count: 3
      constant: slower
      shield: true
      ttc: 8.0
      front_gap: 5.0
      rear_gap: 3.0
      change_ttc: 20.0
      first: left
      escape_ttc: null
      last_ttc: 1.5
ppo:
  total_frames: 400000
  frames_per_batch: 1024
  minibatch_size: 64
  num_epochs: 9
  lr: 0.00057
  lr_schedule: cosine
  lr_final: 0.0
  lr_frames: 600000
  gamma: 0.83
  gae_lambda: 0.95
  clip_epsilon: 0.2
  entropy_coeff: 0.0012
  critic_coeff: 0.5
  loss_critic_type: l2
  normalize_advantage: true
  max_grad_norm: 0.5
  recompute_advantage: false
  compile: false
model:
  name: attention
  hidden_sizes:
  - 128
  - 128
  activation: relu
  obs_norm: true
  embed_sizes:
  - 128
  - 128
  heads: 4
  depth: 1
  closing: false
logger:
  csv: true
  wandb: false
  project: safedrive
checkpoint:
  every_frames: 1024
  keep_frames:
  - 400000
final_eval:
  episodes: 0
  seed: 777
  num_envs: 10
  backend: envpool
tune:
  objectives:
  - env_return
  - collisions_per_100km
  directions:
  - maximize
  - minimize
seed: 4
seed_blocks: true
device: auto
torch_threads: 1
progress: false
resume: null

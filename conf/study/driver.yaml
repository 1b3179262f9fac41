# A study of PPO settings for driving: env return against collisions per 100 km, on the final evaluation of
# each trial (final_eval below: 50 deterministic episodes on eval seed 777, the policy alone).
name: driver
# The study's directory: study.db (Optuna's SQLite storage), one run directory per trial under trials/,
# and the Pareto front (pareto.md, pareto.png). Relaunching the same command resumes the study.
dir: outputs/tune/${.name}
n_trials: 24
# Trials side by side, each capped at its share of the CPUs (torch_threads and the backend's threads).
n_jobs: 2
# Any Optuna sampler, built by Hydra: optuna.samplers.TPESampler, NSGAIISampler, RandomSampler, ...
sampler:
  _target_: optuna.samplers.TPESampler
  seed: 0
  multivariate: true
objectives: [env_return, collisions_per_100km]
directions: [maximize, minimize]
# Every trial's training overrides (a trial is python -m safedrive.train <these> <its values>).
train:
  - ppo.total_frames=100000
  - final_eval.episodes=50
  - logger.wandb=false
# The search space: one Optuna distribution per config key, nested as in the config (float and int: low, high,
# log, step; categorical: choices).
space:
  ppo:
    lr: {type: float, low: 1.0e-4, high: 1.0e-3, log: true}
    gamma: {type: float, low: 0.8, high: 0.99}
    num_epochs: {type: int, low: 4, high: 20}
    minibatch_size: {type: categorical, choices: [64, 128, 256]}
    entropy_coeff: {type: float, low: 1.0e-4, high: 0.05, log: true}
  backend:
    num_envs: {type: categorical, choices: [8, 16, 64]}   # 128, 64 or 16 steps per env in a batch of 1,024
  model:
    hidden_sizes: {type: categorical, choices: [[128, 64], [256, 256]]}
    obs_norm: {type: categorical, choices: [false, true]}

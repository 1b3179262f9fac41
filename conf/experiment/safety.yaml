# @package _global_
# The safety experiment: each variant at 200k frames (about 7 min per run on 2 cores under joblib), CSV logs.
# Sweep it with, for example:
#   python -m safedrive.train -m +experiment=safety variant=baseline,lagrangian seed=1,2,3,4,5 \
#     hydra/launcher=joblib hydra.launcher.n_jobs=2 hydra.sweep.dir=outputs/multirun/safety/main
# Relaunching the same command resumes every job from its checkpoint.
ppo:
  total_frames: 200000
logger:
  csv: true
  wandb: false
progress: false

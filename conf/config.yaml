# safedrive: the default run is the paper's PPO-Baseline on highway-v0 (Table 1).
# Every hyperparameter lives in a config group below; override any key on the command line,
# e.g. `python -m safedrive.train variant=hard seed=1 ppo.total_frames=70000`.
defaults:
  - env: highway
  - backend: envpool
  - variant: baseline
  - ppo: paper
  - model: mlp
  - logger: default
  - _self_

seed: 42
# "auto": CUDA when available, else CPU (paper section 4.2). Or "cpu", "cuda", "cuda:1".
device: auto
# torch intra-op threads: the networks are small, and one thread beats two here (benchmarks/throughput.py).
torch_threads: 1
# Show the progress bar (frames, frames/s, ETA).
progress: true

hydra:
  run:
    dir: outputs/runs/${now:%Y-%m-%d_%H-%M-%S}_${variant.name}_seed${seed}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${variant.name}_seed${seed}
  job:
    chdir: false

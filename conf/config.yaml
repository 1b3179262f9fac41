# safedrive: the default run is the paper's PPO-Baseline on highway-v0 (Table 1).
# Every hyperparameter lives in a config group below; override any key on the command line,
# e.g. `python -m safedrive.train variant=hard seed=1 ppo.total_frames=70000`.
defaults:
  - safedrive_schema         # the schema (safedrive/config/schema.py): unknown keys and wrong types are rejected
  - env: highway
  - backend: envpool
  - variant: baseline
  - ppo: paper
  - model: mlp
  - logger: default
  - _self_

seed: 42
# Seed the training envs by blocks: the collector gets (seed + frames) * envs, so that runs of different seeds
# share no env. false: seed + frames, as runs saved before this key trained (seeds 1 and 2 shared 63 of 64 envs).
seed_blocks: true
# "auto": CUDA when available, else CPU (paper section 4.2). Or "cpu", "cuda", "cuda:1".
device: auto
# torch intra-op threads: the networks are small, and one thread beats two here (benchmarks/throughput.py).
torch_threads: 1
# Show the progress bar (frames, frames/s, ETA).
progress: true
# Continue a killed run: resume=<run dir> picks up its checkpoint and its saved config. A run directory
# that already holds a checkpoint of the same config (e.g. a re-launched sweep) resumes by itself.
resume: null

# Evaluate the final policy when training ends: deterministic, on the plain task (a shield only where it is
# deployed), on an eval seed of its own (not the reported evaluations' 12345); writes eval_final.json.
# 0 episodes: no evaluation. A tuning study (python -m safedrive.tune) reads its objectives there.
final_eval:
  episodes: 0
  seed: 777
  num_envs: 10
  backend: envpool

# What a run returns to a tuning study (or any Hydra sweeper): these metrics of its final evaluation.
tune:
  objectives: [env_return, collisions_per_100km]
  directions: [maximize, minimize]

checkpoint:
  # Write checkpoint.pt (atomically) once this many frames have been collected since the last one, and
  # at the end. At one batch, a kill loses at most the batch in flight.
  every_frames: ${ppo.frames_per_batch}
  # Also keep the first checkpoint at or past each of these frame counts, in <run dir>/snapshots/<frames>/
  # (a run directory of its own, to evaluate), e.g. [300000]. May change on resume.
  keep_frames: []

hydra:
  run:
    # With resume=<run dir>, the run continues in that directory.
    dir: ${safedrive.run_dir:${resume},outputs/runs/${now:%Y-%m-%d_%H-%M-%S}_${variant.name}_seed${seed}}
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${variant.name}_seed${seed}
  job:
    chdir: false
  # Hydra's record of each invocation; a resumed run keeps the first one and adds .hydra_resume/.
  output_subdir: ${safedrive.output_subdir:${resume}}

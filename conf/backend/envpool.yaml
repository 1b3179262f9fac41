defaults:
  - /schema/backend/envpool@_here_
  - _self_

# EnvPool's C++ port of highway-env: num_envs envs in one process, stepped by num_threads threads.
# The 1,024 frames of a batch are spread over num_envs envs (16 steps each at 64 envs); with
# backend.num_envs=1 one env makes the whole rollout, as in the paper.
name: envpool
num_envs: 64
num_threads: 2

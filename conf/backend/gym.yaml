defaults:
  - /schema/backend/gym@_here_
  - _self_

# The reference: highway-env itself through TorchRL's GymEnv (about 4-5 steps/s per core).
name: gym
# Env processes stepped in lockstep by a MultiSyncCollector (1 = the env runs in the training process).
num_workers: 1

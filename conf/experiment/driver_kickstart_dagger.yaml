# @package _global_
# The teacher-guided driver with DAgger's aggregated dataset and a wider network
# (docs/safety/driver.md#the-ablation): driver_kickstart_early, with the teacher term computed on states drawn
# from every state visited so far (variant.agent.aggregate, all 300k of them), and ego-attention twice as wide
# (embeddings and head of 128, 4 heads). Both raise the student's agreement with its teacher.
#   python -m safedrive.train +experiment=driver_kickstart_dagger seed=1
defaults:
  - driver_kickstart_early
  - _self_
model:
  embed_sizes: [128, 128]
  heads: 4
  hidden_sizes: [128, 128]
variant:
  agent:
    aggregate: 300000

# Separate policy and value MLPs (paper Table 1): two hidden layers, 128 then 64 units, ReLU.
name: mlp
hidden_sizes: [128, 64]
activation: relu
# Standardise the observation by running statistics inside each network (not in the paper; ours: off).
obs_norm: false

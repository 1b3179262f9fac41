# PPO hyperparameters (paper Table 1; the keys the paper does not give follow common PPO defaults).
total_frames: 35000
frames_per_batch: 1024     # "rollout steps per update"
minibatch_size: 256        # "batch size"
num_epochs: 20
lr: 3.0e-4
gamma: 0.98
gae_lambda: 0.95           # not in the paper; ours
clip_epsilon: 0.2
entropy_coeff: 0.0         # not in the paper; ours
critic_coeff: 0.5          # not in the paper; ours
loss_critic_type: l2       # the paper's "MSE loss" for the value function
normalize_advantage: true  # not in the paper; ours
max_grad_norm: 0.5         # not in the paper; ours
recompute_advantage: true  # GAE at the start of each epoch (TorchRL's reference PPO); false: once per batch

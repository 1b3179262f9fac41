# PPO hyperparameters (paper Table 1; the keys the paper does not give follow common PPO defaults).
total_frames: 35000
frames_per_batch: 1024     # "rollout steps per update"
minibatch_size: 256        # "batch size"
num_epochs: 20
lr: 3.0e-4
# The learning rate over the run (not in the paper; ours): constant, or annealed from lr to lr_final over the
# run's frames, linearly (CleanRL's anneal_lr with lr_final 0) or by half a cosine.
lr_schedule: constant      # constant, linear or cosine
lr_final: 0.0              # the rate of the last frames of linear and cosine, in [0, lr]
lr_frames: null            # the frames the schedule spans (null: the run's); more: the run stops short of its end
gamma: 0.98
gae_lambda: 0.95           # not in the paper; ours
clip_epsilon: 0.2
entropy_coeff: 0.0         # not in the paper; ours
critic_coeff: 0.5          # not in the paper; ours
loss_critic_type: l2       # the paper's "MSE loss" for the value function
normalize_advantage: true  # not in the paper; ours
max_grad_norm: 0.5         # not in the paper; ours
# GAE once per batch (false), or again at the start of each of the 20 epochs (true, TorchRL's reference PPO).
# Measured over 5 seeds of the 35k baseline: 45.8 [43.5, 48.2] (false) against 47.8 [42.9, 52.7] (true) final
# env return, Welch p = 0.35; false makes the update about 15% cheaper.
recompute_advantage: false
# torch.compile the PPO loss (forward and backward). The first run on a machine compiles for about 17 s (later
# runs reuse inductor's on-disk cache: about 3 s); each minibatch is then cheaper. Pays off on long runs only:
# see docs/performance.md.
compile: false

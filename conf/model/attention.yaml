# Ego-attention (Leurent and Mercat 2019, "Social attention for autonomous decision-making in dense traffic"),
# separate for the policy and the value: each vehicle row embedded by one shared MLP, multi-head attention with
# the ego's embedding as the query over the present vehicles (absent rows masked by their presence feature),
# then an MLP head. Not in the paper; highway-env's maintainer recommends it over an MLP on Kinematics.
name: attention
embed_sizes: [64, 64]      # the per-vehicle embedding's widths; the last is the attention's width
heads: 2                   # attention heads (a divisor of the last embedding width)
depth: 1                   # attention layers, each added to the ego's query
hidden_sizes: [64, 64]     # the head MLP after the attention
# Append each vehicle row's closing rate, an inverse time to collision in 1/s (the closing speed over the bumper
# gap along the road), to its features before the embedding (ours; docs/safety/driver.md#levers-measured-not-to-help).
closing: false
activation: relu
# Standardise each feature by running statistics over all vehicle rows (one set of statistics per feature).
obs_norm: false

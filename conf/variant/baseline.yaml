# PPO-Baseline: the env's reward, no safety constraint.
name: baseline

# PPO-Baseline: the env's reward, no safety constraint, the plain PPO agent.
name: baseline
title: PPO-Baseline
colour: "#1f77b4"
order: 0

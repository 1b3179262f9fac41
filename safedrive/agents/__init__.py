"""The agents: PPO, PPO-Lagrangian and its multiplier, their networks and numerical guards."""

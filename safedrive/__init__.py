"""safedrive: safe PPO agents for highway driving, as a TorchRL pipeline."""

__version__ = "0.1.0"

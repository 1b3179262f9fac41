"""Tuning: resumable Optuna studies over any config keys, each trial an ordinary training run."""

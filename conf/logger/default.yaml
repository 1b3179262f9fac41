# CSV files and an offline W&B run, both in the run directory. No network is used.
csv: true
wandb: true
project: safedrive

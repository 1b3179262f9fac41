csv: false
wandb: false
project: safedrive

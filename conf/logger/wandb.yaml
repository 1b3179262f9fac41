csv: false
wandb: true
project: safedrive

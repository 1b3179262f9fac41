csv: true
wandb: false
project: safedrive
